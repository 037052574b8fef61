"""The serial frame format as literal bytes (README table), against every implementation of it.

The golden frames were written from the README: fields little-endian, CRC-16/CCITT-FALSE over
LEN..VALUES (not the SOF) appended high byte first; their CRCs were computed with the standard
library's binascii.crc_hqx, not with any code of this package. A mistake made the same way in the
driver's encoder and decoder (say, the CRC's byte order) fails here even though they agree.
"""
import binascii
import os
import select
import time

import pytest

from chordata_driver import serial_protocol as sp
from chordata_driver.testing import host_firmware
from chordata_driver.testing.fake_valve_mcu import WireCodec

H = bytes.fromhex
GOLDEN = {   # name: (bytes, Frame)
    'setpoints': (H('a5 17 01 34 12 00 09 0000 a00f d204 0100 0001 ffff c409 e703 6400 9e42'),
                  sp.Frame(sp.SETPOINTS, 0x1234, 0, (0, 4000, 1234, 1, 256, 65535, 2500, 999, 100))),
    'vent': (H('a5 05 02 ff ff 00 00 8d 52'), sp.Frame(sp.VENT, 0xFFFF, 0, ())),
    'ack_watchdog_flag': (H('a5 17 81 02 01 01 09' + ' b004' * 9 + ' f9e0'), sp.Frame(sp.ACK, 0x0102, 1, (1200,) * 9)),
    'nak_out_of_range': (H('a5 05 82 07 00 03 00 2f 3c'), sp.Frame(sp.NAK, 7, 3, ())),
}
ACK_VENTED_FFFF = H('a5 17 81 ff ff 00 09' + ' 0000' * 9 + ' 0d df')     # the board's answer to 'vent'
NAK_3_1234 = H('a5 05 82 34 12 03 00 b5 0a')                            # its answer to 'setpoints' (65535)
NAK_1_0042 = H('a5 05 82 42 00 01 00 9b 87')                            # to an ACK sent as a request
ACK_AS_REQUEST_0042 = H('a5 05 81 42 00 00 00 46 64')


def swapped_crc(data):
    return data[:-2] + data[-1:] + data[-2:-1]


@pytest.mark.parametrize('name', GOLDEN)
def test_the_golden_frames_follow_the_readme(name):
    """The literals themselves: SOF, LEN = 5 + 2N, N, CRC over LEN..VALUES, big-endian, at the end."""
    data, f = GOLDEN[name]
    assert data[0] == 0xA5 and data[1] == 5 + 2 * data[6] == len(data) - 4
    assert data[2] == f.type and data[3:5] == f.seq.to_bytes(2, 'little') and data[5] == f.flags
    assert int.from_bytes(data[-2:], 'big') == binascii.crc_hqx(data[1:-2], 0xFFFF)


@pytest.mark.parametrize('name', GOLDEN)
def test_the_driver_encodes_and_decodes_the_golden_bytes(name):
    data, f = GOLDEN[name]
    assert sp.encode(f) == data
    assert sp.FrameDecoder().feed(data) == [f]
    assert sp.crc16_ccitt(data[1:-2]) == int.from_bytes(data[-2:], 'big')


@pytest.mark.parametrize('name', GOLDEN)
def test_the_fake_device_encodes_and_decodes_the_golden_bytes(name):
    data, f = GOLDEN[name]
    assert WireCodec.build(f.type, f.seq, f.flags, f.counts) == data
    assert WireCodec().feed(data) == [(f.type, f.seq, f.flags, f.counts)]


@pytest.mark.parametrize('name', GOLDEN)
def test_decoders_refuse_a_swapped_crc_and_every_flipped_bit(name):
    data, _ = GOLDEN[name]
    for dec in (sp.FrameDecoder(), WireCodec()):
        assert dec.feed(swapped_crc(data)) == []
    for i in range(1, len(data)):                 # the CRC covers LEN..VALUES and itself: every byte
        for bit in range(8):
            bad = bytearray(data)
            bad[i] ^= 1 << bit
            assert sp.FrameDecoder().feed(bytes(bad)) == [], (i, bit)
    # the SOF is not covered: another start byte is simply not a frame start
    assert sp.FrameDecoder().feed(b'\x5a' + data[1:]) == []


def test_crc_agrees_with_the_standard_library_on_any_bytes():
    rng = __import__('random').Random(1)
    for _ in range(200):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 80)))
        assert sp.crc16_ccitt(data) == binascii.crc_hqx(data, 0xFFFF) == WireCodec.crc(data)


def test_the_flags_byte_reaches_the_transport(monkeypatch):
    """ACK FLAGS bit 0 (the device's watchdog vented) is read from offset 5, not from elsewhere."""
    data, f = GOLDEN['ack_watchdog_flag']
    assert sp.FrameDecoder().feed(data)[0].flags == sp.FLAG_WATCHDOG
    no_flag = sp.encode(sp.Frame(sp.ACK, 0x0102, 0, f.counts))
    assert no_flag[5] == 0 and sp.FrameDecoder().feed(no_flag)[0].flags == 0


# --- the firmware's host build, byte for byte -------------------------------------------------

def exchange(fd, data, timeout=0.5, expect=None):
    os.write(fd, data)
    got, deadline = b'', time.monotonic() + timeout
    while time.monotonic() < deadline and (expect is None or len(got) < expect):
        r, _, _ = select.select([fd], [], [], 0.02)
        if r:
            got += os.read(fd, 4096)
    return got


def test_the_firmware_answers_golden_requests_with_golden_bytes(firmware_exe):
    with host_firmware.HostFirmware(firmware_exe) as fw:
        fd = host_firmware.open_raw(fw.port)
        try:
            assert exchange(fd, GOLDEN['vent'][0], expect=len(ACK_VENTED_FFFF)) == ACK_VENTED_FFFF
            assert exchange(fd, GOLDEN['setpoints'][0], expect=len(NAK_3_1234)) == NAK_3_1234   # 655.35 kPa
            assert exchange(fd, ACK_AS_REQUEST_0042, expect=len(NAK_1_0042)) == NAK_1_0042
            assert exchange(fd, swapped_crc(GOLDEN['vent'][0]), timeout=0.2) == b''           # ignored
            # junk, a truncated frame, then a good one: it resynchronises and answers the good one
            junk = b'\x00\xa5\xff' + GOLDEN['vent'][0][:5]
            assert exchange(fd, junk + GOLDEN['vent'][0], expect=len(ACK_VENTED_FFFF)).endswith(ACK_VENTED_FFFF)
        finally:
            os.close(fd)
        received, violations, counts = fw.snapshot()
    assert [r.seq for r in received] == [0xFFFF] and counts['duplicates'] == 1
    assert counts['naks'] == 2
