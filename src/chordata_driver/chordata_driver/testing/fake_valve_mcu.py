"""A fake valve microcontroller on a pseudo-terminal pair, as strict as the firmware (no rclpy).

It speaks the serial frame format on the master side of a pty; the driver opens `fake.port` (the
slave device, e.g. /dev/pts/7) as if it were the USB serial port of the real board.  It parses and
builds frames with its OWN code (fake_valve_codec.WireCodec, written from the README's table, not
from serial_protocol), so a mistake made the same way in the driver's encoder and decoder still fails.
Every frame is checked (CRC, length, type, channel count, sequence, per-channel range); frames that
break a rule are refused with a NAK and recorded in `violations`.  Faults can be injected per
request, on the bytes (wire_faults): 'drop_request' (the frame is lost on the wire),
'corrupt_request' (a bit flipped: the fake's decoder must reject it), 'drop_ack', 'corrupt_ack'
(a bit of the ACK flipped), 'junk_ack' (noise before the ACK), 'truncate_ack' (half an ACK).
Measured pressures follow the setpoints with a first-order lag.  Used by the tests and for dry runs.
"""
import math
import os
import random
import select
import threading
import time
import tty
from dataclasses import dataclass

from chordata_driver.testing.fake_valve_codec import (  # noqa: F401
    ACK,
    FLAG_WATCHDOG,
    NAK,
    NAK_BAD_COUNT,
    NAK_BAD_TYPE,
    NAK_OUT_OF_RANGE,
    SETPOINTS,
    SOF,
    VENT,
    WireCodec,
)
from chordata_driver.testing.wire_faults import FAULTS, FrameSplitter, damage_answer, flip_bit


@dataclass
class Received:
    t: float          # time.monotonic() at receipt
    seq: int
    type: int
    kpa: tuple


class RandomFaults:
    """A fault per request drawn with the given probabilities (seeded)."""

    def __init__(self, seed=0, **probs):
        unknown = set(probs) - set(FAULTS)
        if unknown:
            raise ValueError(f'unknown faults {sorted(unknown)}; known: {FAULTS}')
        self.rng = random.Random(seed)
        self.probs = probs

    def __call__(self, index):
        r = self.rng.random()
        for name, p in self.probs.items():
            if r < p:
                return name
            r -= p
        return 'ok'


@dataclass
class _Frame:
    type: int
    seq: int
    flags: int
    counts: tuple


class FakeValveMCU:
    def __init__(self, n_channels=9, max_kpa=40.0, tau_s=0.05, faults=None, watchdog_s=0.5):
        self.n_channels = n_channels
        self.max_counts = [round(m * 100) for m in
                           (max_kpa if hasattr(max_kpa, '__len__') else [max_kpa] * n_channels)]
        self.tau_s, self.watchdog_s = tau_s, watchdog_s
        self.faults = faults or (lambda i: 'ok')
        self.received = []          # every accepted new request (not the retries)
        self.violations = []        # what the driver did wrong
        self.counts = dict(requests=0, duplicates=0, seq_gaps=0, watchdog_vents=0, rx_errors=0,
                           **{f: 0 for f in FAULTS})
        self.setpoints = [0.0] * n_channels
        self.measured = [0.0] * n_channels
        self._lock = threading.Lock()
        self._last_seq = None
        self._last_t = time.monotonic()
        self._last_rx = None
        self._flags = 0
        self._ack_flags = 0
        self._split = FrameSplitter()          # where the wire faults cut (before our decoder)
        self._dec = WireCodec()
        self._broken = False                   # we corrupted a request since the last good frame
        self._answer_fault = {}
        self._stop = threading.Event()
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._thread = threading.Thread(target=self._run, name='fake-valve-mcu', daemon=True)

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        """Close the pty: to the driver, as if the board were unplugged."""
        self._stop.set()
        self._thread.join(timeout=2)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def snapshot(self):
        with self._lock:
            return list(self.received), list(self.violations), dict(self.counts)

    def _run(self):
        while not self._stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.02)
            now = time.monotonic()
            self._lag(now)
            if self._last_rx is not None and now - self._last_rx > self.watchdog_s and any(self.setpoints):
                self.setpoints = [0.0] * self.n_channels        # the firmware's own watchdog
                self._flags |= FLAG_WATCHDOG
                with self._lock:
                    self.counts['watchdog_vents'] += 1
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:              # no process has the slave open at the moment
                time.sleep(0.01)
                continue
            for is_frame, piece in self._split.feed(data):
                self._receive(self._wire(piece) if is_frame else piece)

    def _wire(self, frame):
        """One request as the wire delivers it under this request's fault."""
        with self._lock:
            index = self.counts['requests']
            self.counts['requests'] += 1
            fault = self.faults(index)
            self.counts[fault] += 1
        if fault == 'drop_request':
            return b''
        if fault == 'corrupt_request':
            self._broken = True
            return flip_bit(frame, index)
        self._answer_fault[frame[3] | frame[4] << 8] = fault
        return frame

    def _receive(self, data):
        errors = self._dec.errors
        frames = self._dec.feed(data)
        if self._dec.errors != errors:
            with self._lock:
                self.counts['rx_errors'] = self._dec.errors
                if not self._broken:
                    self.violations.append(f'malformed bytes on the wire ({self._dec.errors} bytes dropped '
                                           'by the decoder so far)')
        for f in frames:
            self._broken = False
            self._handle(_Frame(*f), time.monotonic())

    def _lag(self, now):
        a = 1.0 - math.exp(-(now - self._last_t) / self.tau_s)
        self.measured = [m + (s - m) * a for m, s in zip(self.measured, self.setpoints)]
        self._last_t = now

    def _handle(self, f, now):
        fault = self._answer_fault.pop(f.seq, 'ok')
        nak = self._check(f)
        if nak:
            self._send(NAK, f.seq, nak, (), 'ok')
            return
        self._last_rx = now
        if f.seq == self._last_seq:
            with self._lock:
                self.counts['duplicates'] += 1
        else:
            if self._last_seq is not None and f.seq != (self._last_seq + 1) & 0xFFFF:
                with self._lock:
                    self.counts['seq_gaps'] += 1
            self._last_seq = f.seq
            self._ack_flags = self._flags            # reported once, in the ACK of this request
            self._flags &= ~FLAG_WATCHDOG
            self.setpoints = [c / 100 for c in f.counts] if f.type == SETPOINTS else [0.0] * self.n_channels
            with self._lock:
                self.received.append(Received(now, f.seq, f.type, tuple(self.setpoints)))
        counts = [min(0xFFFF, math.floor(max(0.0, m) * 100 + 1e-6)) for m in self.measured]
        self._send(ACK, f.seq, self._ack_flags, counts, fault)

    def _check(self, f):
        def bad(code, why):
            with self._lock:
                self.violations.append(f'frame seq {f.seq}: {why}')
            return code
        if f.type == SETPOINTS:
            if len(f.counts) != self.n_channels:
                return bad(NAK_BAD_COUNT, f'{len(f.counts)} channels, expected {self.n_channels}')
            for i, (c, m) in enumerate(zip(f.counts, self.max_counts)):
                if c > m:
                    return bad(NAK_OUT_OF_RANGE, f'channel {i} = {c / 100:.2f} kPa > {m / 100} kPa')
            return 0
        if f.type == VENT:
            return bad(NAK_BAD_COUNT, 'VENT with channel values') if f.counts else 0
        return bad(NAK_BAD_TYPE, f'type 0x{f.type:02x} is not a request')

    def _send(self, ftype, seq, flags, counts, fault):
        data = damage_answer(WireCodec.build(ftype, seq, flags, counts), fault, seq)
        try:
            os.write(self.master, data)
        except OSError:
            pass
