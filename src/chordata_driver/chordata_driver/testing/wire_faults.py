"""Faults on the wire between the valve driver and a valve device, as bytes (no rclpy).

FrameSplitter cuts a byte stream into frame-sized pieces by SOF and LEN alone (no CRC check: that
is the receiver's job), so a fault can hit one whole request or answer: dropped, a bit flipped,
truncated, junk put before it. FaultyWire is a pty in front of any device (FakeValveMCU or the
firmware's host build): the driver opens `wire.port`; the corrupted bytes reach the device's
decoder (request faults) or the driver's decoder (answer faults), never a shortcut around them.
Fault names (one per request, chosen by `faults(index)`): ok, drop_request, corrupt_request,
drop_ack, corrupt_ack, junk_ack, truncate_ack.
"""
import os
import random
import select
import threading
import tty

SOF = 0xA5
FAULTS = ('ok', 'drop_request', 'corrupt_request', 'drop_ack', 'corrupt_ack', 'junk_ack', 'truncate_ack')
JUNK = b'\x00\xa5\xff\x13'


class FrameSplitter:
    """feed(bytes) -> [(is_frame, bytes)]: whole frames by LEN, and the bytes between them as junk."""

    def __init__(self):
        self._buf = bytearray()

    def feed(self, data):
        self._buf.extend(data)
        out = []
        while self._buf:
            start = self._buf.find(SOF)
            if start:
                cut = len(self._buf) if start < 0 else start
                out.append((False, bytes(self._buf[:cut])))
                del self._buf[:cut]
                continue
            if len(self._buf) < 2:
                break
            length = self._buf[1]
            if length < 5 or length > 69 or (length - 5) % 2:
                out.append((False, bytes(self._buf[:1])))
                del self._buf[:1]
                continue
            if len(self._buf) < length + 4:
                break
            out.append((True, bytes(self._buf[:length + 4])))
            del self._buf[:length + 4]
        return out


def seq_of(frame):
    return frame[3] | frame[4] << 8 if len(frame) >= 5 else None


def flip_bit(data, seed):
    """One bit flipped past the SOF (a CRC-16 catches every single-bit error)."""
    rng = random.Random(seed)
    out = bytearray(data)
    out[rng.randrange(1, len(out))] ^= 1 << rng.randrange(8)
    return bytes(out)


def damage_answer(data, fault, seed):
    """The bytes the host receives for an answer under `fault` (b'' when dropped)."""
    if fault == 'drop_ack':
        return b''
    if fault == 'corrupt_ack':
        return flip_bit(data, seed)
    if fault == 'junk_ack':
        return JUNK + data
    if fault == 'truncate_ack':               # cut off mid-frame: the decoder must not wait forever
        return data[:len(data) // 2]
    return data


class FaultyWire:
    """A pty between the driver (on `port`) and a started device (on device.port)."""

    def __init__(self, device, faults):
        self.device, self.faults = device, faults
        self.counts = {f: 0 for f in FAULTS}
        self.injected_request_faults = 0
        self._index = 0
        self._pending = {}            # SEQ -> the fault for the answer to that request
        self._up, self._down = FrameSplitter(), FrameSplitter()
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._dev = os.open(device.port, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self._dev)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='faulty-wire', daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=2)
        for fd in (self.master, self._slave, self._dev):
            try:
                os.close(fd)
            except OSError:                   # closed already
                pass

    def snapshot(self):
        received, violations, counts = self.device.snapshot()
        if self.injected_request_faults:       # the device saw the bytes we broke: not the driver's doing
            violations = [v for v in violations if not v.startswith('malformed bytes')]
        counts.update(self.counts)
        return received, violations, counts

    def _run(self):
        while not self._stop.is_set():
            r, _, _ = select.select([self.master, self._dev], [], [], 0.02)
            if self.master in r:
                try:
                    data = os.read(self.master, 4096)
                except OSError:               # the driver has the port closed
                    data = b''
                for is_frame, piece in self._up.feed(data):
                    os.write(self._dev, self._request(piece) if is_frame else piece)
            if self._dev in r:
                for is_frame, piece in self._down.feed(os.read(self._dev, 4096)):
                    fault = self._pending.pop(seq_of(piece), 'ok') if is_frame else 'ok'
                    try:
                        os.write(self.master, damage_answer(piece, fault, self._index) if is_frame else piece)
                    except OSError:
                        pass

    def _request(self, frame):
        fault = self.faults(self._index)
        self._index += 1
        self.counts[fault] += 1
        if fault == 'drop_request':
            self.injected_request_faults += 1
            return b''
        if fault == 'corrupt_request':
            self.injected_request_faults += 1
            return flip_bit(frame, self._index)
        self._pending[seq_of(frame)] = fault
        return frame
