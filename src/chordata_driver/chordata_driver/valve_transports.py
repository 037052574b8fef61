"""Transports from the valve driver to the valve hardware (no rclpy).

Every transport has open(), write_setpoints(kpa) -> measured kPa (n,) or None, vent() -> measured
or None, close(), reconnect(), and a `stats` dict for diagnostics. A device that vanishes (USB
unplugged, the controller's TCP server gone) raises LinkLost, with the port closed; the driver
then calls reconnect() now and then until the device is back.  Backends: serial (the binary frames of
serial_protocol to a microcontroller), modbus (holding registers of a Modbus TCP/RTU valve
controller: valve_modbus.py), null (accepts and reports setpoints, for dry runs).
"""
import time

import numpy as np

from chordata_driver import serial_protocol as sp


class TransportError(RuntimeError):
    """The device cannot be reached or answered in a way the protocol forbids."""


class LinkLost(TransportError):
    """The device is gone (not merely silent): the transport closed it; reconnect() reopens it."""


class ValveTransport:
    name = 'base'
    last_ok = True          # whether the last write reached the device (False: no answer)

    def __init__(self):
        self.stats = {}

    def open(self):
        raise NotImplementedError

    def reconnect(self):
        """Reopen a lost device; TransportError while it is still gone."""
        self.close()
        self.open()

    def write_setpoints(self, kpa):
        raise NotImplementedError

    def vent(self):
        return self.write_setpoints(np.zeros(self.n_channels))

    def close(self):
        raise NotImplementedError


class NullTransport(ValveTransport):
    """Accepts setpoints and reports them back as measured (no hardware)."""
    name = 'null'

    def __init__(self, n_channels=9):
        super().__init__()
        self.n_channels = n_channels
        self.is_open = False
        self.last = np.zeros(n_channels)
        self.stats = dict(frames_sent=0)

    def open(self):
        self.is_open = True

    def write_setpoints(self, kpa):
        if not self.is_open:
            raise TransportError('null transport: write before open')
        kpa = np.asarray(kpa, dtype=float)
        if kpa.shape != (self.n_channels,):
            raise ValueError(f'null transport: {kpa.shape} setpoints, expected ({self.n_channels},)')
        self.last = kpa.copy()
        self.stats['frames_sent'] += 1
        return self.last.copy()

    def close(self):
        self.is_open = False


class SerialTransport(ValveTransport):
    """The serial_protocol frames over a serial port (pyserial), with retries on lost/bad ACKs.

    Each request waits ack_timeout_s for the ACK with its sequence number and is sent again, with
    the same sequence number, up to `retries` more times; then write_setpoints returns None.
    A NAK raises TransportError (the device refused a frame: a bug, never retried).
    """
    name = 'serial'

    def __init__(self, port, baudrate=115200, n_channels=9, ack_timeout_s=0.02, retries=2,
                 serial_factory=None):
        super().__init__()
        if not port:
            raise ValueError('serial transport: parameter serial.port is required (e.g. /dev/ttyACM0)')
        self.port, self.baudrate, self.n_channels = port, int(baudrate), int(n_channels)
        self.ack_timeout_s, self.retries = float(ack_timeout_s), int(retries)
        self._factory = serial_factory
        self._ser = None
        self._dec = sp.FrameDecoder()
        self._seq = 0
        self.device_flags = 0
        self.stats = dict(frames_sent=0, acks=0, retries=0, lost=0, stale_acks=0, naks=0,
                          rx_crc_errors=0, rx_junk_bytes=0, device_watchdog=False)

    def open(self):
        import serial
        factory = self._factory or serial.Serial
        try:
            self._ser = factory(self.port, self.baudrate, timeout=0, write_timeout=1.0)
        except (serial.SerialException, OSError) as e:
            raise TransportError(f'serial transport: cannot open {self.port}: {e}') from e
        self._ser.reset_input_buffer()
        self._dec.reset()

    def write_setpoints(self, kpa):
        kpa = np.asarray(kpa, dtype=float)
        if kpa.shape != (self.n_channels,):
            raise ValueError(f'serial transport: {kpa.shape} setpoints, expected ({self.n_channels},)')
        return self._request(sp.SETPOINTS, sp.kpa_to_counts(kpa))

    def vent(self):
        return self._request(sp.VENT, ())

    def _request(self, ftype, counts):
        import serial
        if self._ser is None:
            raise TransportError('serial transport: write before open')
        try:
            return self._exchange(ftype, counts)
        except (serial.SerialException, OSError) as e:     # unplugged: the port itself failed
            self.close()
            raise LinkLost(f'serial transport: lost {self.port}: {e}') from e

    def close(self):
        if self._ser is not None:
            try:
                self._ser.close()
            except Exception:  # noqa: BLE001 - closing a port whose device is gone may fail: it is closed
                pass
            self._ser = None

    def _exchange(self, ftype, counts):
        self._seq = (self._seq + 1) & 0xFFFF
        data = sp.encode(sp.Frame(ftype, self._seq, 0, counts))
        for attempt in range(self.retries + 1):
            if attempt:
                self.stats['retries'] += 1
            self._ser.write(data)
            self.stats['frames_sent'] += 1
            ack = self._wait_ack(self._seq)
            if ack is not None:
                self.stats['acks'] += 1
                self.device_flags = ack.flags
                self.stats['device_watchdog'] = bool(ack.flags & sp.FLAG_WATCHDOG)
                self.last_ok = True
                return np.asarray(ack.kpa) if ack.counts else None
        self.stats['lost'] += 1
        self.last_ok = False
        return None

    def _wait_ack(self, seq):
        deadline = time.monotonic() + self.ack_timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._ser.timeout = remaining
            chunk = self._ser.read(max(1, self._ser.in_waiting))
            if not chunk:
                continue
            for f in self._dec.feed(chunk):
                self.stats['rx_crc_errors'] = self._dec.crc_errors
                self.stats['rx_junk_bytes'] = self._dec.junk_bytes
                if f.seq != seq:
                    self.stats['stale_acks'] += 1
                    continue
                if f.type == sp.NAK:
                    self.stats['naks'] += 1
                    raise TransportError(f'serial transport: device refused frame {seq} (NAK code {f.flags})')
                if f.type == sp.ACK:
                    if f.counts and len(f.counts) != self.n_channels:
                        raise TransportError(f'serial transport: ACK carries {len(f.counts)} channels, '
                                             f'expected {self.n_channels}')
                    return f
            self.stats['rx_crc_errors'] = self._dec.crc_errors
            self.stats['rx_junk_bytes'] = self._dec.junk_bytes
