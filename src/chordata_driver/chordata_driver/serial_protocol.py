"""The binary frame format between the valve driver and the valve microcontroller (no rclpy).

Every frame, in both directions (all multi-byte integers little-endian except the CRC):

    offset  size  field
    0       1     SOF    0xA5, start of frame
    1       1     LEN    number of bytes from TYPE to the end of VALUES (5 + 2 * N)
    2       1     TYPE   0x01 SETPOINTS, 0x02 VENT (host -> device); 0x81 ACK, 0x82 NAK (device -> host)
    3       2     SEQ    uint16; the host increments it for every new request (wrapping at 65536)
                         and reuses it when it retries; the device echoes it in its ACK/NAK
    5       1     FLAGS  host: 0; ACK: bit 0 = the device's own watchdog has vented since the last
                         new request (other bits 0); NAK: the error code (NAK_* below)
    6       1     N      number of channels that follow (SETPOINTS and ACK: 9 on Chordata; VENT: 0)
    7       2N    VALUES uint16 per channel, units of 0.01 kPa (SETPOINTS: setpoints; ACK: measured)
    7+2N    2     CRC    CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over LEN..VALUES, big-endian

Framing is by length, not by byte stuffing: a receiver hunts for SOF, reads LEN, takes LEN + 2
more bytes and checks the CRC; if LEN is impossible or the CRC fails it drops only the SOF byte
and hunts again from the next byte, so it resynchronises after any corruption.
"""
import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass

SOF = 0xA5
SETPOINTS = 0x01
VENT = 0x02
ACK = 0x81
NAK = 0x82
TYPES = (SETPOINTS, VENT, ACK, NAK)

FLAG_WATCHDOG = 0x01

NAK_BAD_TYPE = 1
NAK_BAD_COUNT = 2
NAK_OUT_OF_RANGE = 3

UNIT_KPA = 0.01             # one count of VALUES
MAX_CHANNELS = 32
HEADER = 5                  # TYPE, SEQ (2), FLAGS, N
MAX_LEN = HEADER + 2 * MAX_CHANNELS


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


@dataclass(frozen=True)
class Frame:
    type: int
    seq: int
    flags: int = 0
    counts: tuple[int, ...] = ()   # raw uint16 values (units of 0.01 kPa)

    @property
    def kpa(self) -> list[float]:
        return [c * UNIT_KPA for c in self.counts]


def kpa_to_counts(values_kpa: Iterable[float]) -> tuple[int, ...]:
    """kPa -> uint16 counts of 0.01 kPa, rounded down (the wire value never exceeds the setpoint).

    ValueError outside 0..655.35 kPa or non-finite.
    """
    out: list[int] = []
    for i, v in enumerate(values_kpa):
        c = math.floor(float(v) * 100.0 + 1e-6) if math.isfinite(v) else None
        if c is None or not 0 <= c <= 0xFFFF:
            raise ValueError(f'channel {i}: {v!r} kPa cannot be encoded (0..655.35 kPa)')
        out.append(c)
    return tuple(out)


def encode(frame: Frame) -> bytes:
    if frame.type not in TYPES:
        raise ValueError(f'unknown frame type 0x{frame.type:02x}')
    n = len(frame.counts)
    if n > MAX_CHANNELS:
        raise ValueError(f'{n} channels: at most {MAX_CHANNELS} fit in a frame')
    body = struct.pack(f'<BBHBB{n}H', HEADER + 2 * n, frame.type, frame.seq & 0xFFFF,
                       frame.flags & 0xFF, n, *frame.counts)
    return bytes([SOF]) + body + struct.pack('>H', crc16_ccitt(body))


class FrameDecoder:
    """Incremental decoder: feed() bytes, get complete frames; counts what it had to drop."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        self.bad_length = 0
        self.junk_bytes = 0

    def feed(self, data: bytes) -> list[Frame]:
        self._buf.extend(data)
        frames: list[Frame] = []
        while True:
            start = self._buf.find(SOF)
            if start < 0:
                self.junk_bytes += len(self._buf)
                self._buf.clear()
                return frames
            if start:
                self.junk_bytes += start
                del self._buf[:start]
            if len(self._buf) < 2:
                return frames
            length = self._buf[1]
            if length < HEADER or length > MAX_LEN or (length - HEADER) % 2:
                self.bad_length += 1
                del self._buf[:1]
                continue
            total = 2 + length + 2
            if len(self._buf) < total:
                return frames
            body = bytes(self._buf[1:2 + length])
            crc = struct.unpack('>H', self._buf[2 + length:total])[0]
            if crc16_ccitt(body) != crc:
                self.crc_errors += 1
                del self._buf[:1]
                continue
            _, ftype, seq, flags, n = struct.unpack('<BBHBB', body[:6])
            if 2 * n != length - HEADER:
                self.bad_length += 1
                del self._buf[:1]
                continue
            counts = struct.unpack(f'<{n}H', body[6:])
            frames.append(Frame(ftype, seq, flags, counts))
            del self._buf[:total]

    def reset(self) -> None:
        self._buf.clear()
