"""Transports from the valve driver to the valve hardware (no rclpy).

Every transport has open(), write_setpoints(kpa) -> measured kPa (n,) or None, vent() -> measured
or None, close(), reconnect(), and a `stats` dict for diagnostics. A device that vanishes (USB
unplugged, the controller's TCP server gone) raises LinkLost, with the port closed; the driver
then calls reconnect() now and then until the device is back.  Backends: serial (the binary frames of
serial_protocol to a microcontroller), modbus (holding registers of a Modbus TCP/RTU valve
controller), null (accepts and reports setpoints, for dry runs).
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
            except Exception:           # closing a port whose device is gone may fail: it is closed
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


class ModbusTransport(ValveTransport):
    """Setpoints to holding registers of a Modbus TCP or RTU valve controller (pymodbus).

    Register map (parameters): n_channels holding registers from setpoint_address, one per
    channel, value = round(kPa * scale) as uint16; measured pressures read back from
    measured_address (input registers, or holding registers, or not at all) with the same scale.
    """
    name = 'modbus'

    def __init__(self, mode='tcp', host='', port=502, serial_port='', baudrate=19200,
                 device_id=1, setpoint_address=0, measured_address=0, measured_kind='input',
                 scale=100.0, n_channels=9, timeout_s=0.5):
        super().__init__()
        if mode not in ('tcp', 'rtu'):
            raise ValueError(f"modbus transport: modbus.mode must be 'tcp' or 'rtu', got {mode!r}")
        if mode == 'tcp' and not host:
            raise ValueError('modbus transport: parameter modbus.host is required for mode tcp')
        if mode == 'rtu' and not serial_port:
            raise ValueError('modbus transport: parameter modbus.serial_port is required for mode rtu')
        if measured_kind not in ('input', 'holding', 'none'):
            raise ValueError(f"modbus transport: modbus.measured_kind must be input, holding or none, "
                             f'got {measured_kind!r}')
        if not scale > 0:
            raise ValueError(f'modbus transport: modbus.scale must be > 0, got {scale}')
        self.mode, self.host, self.port = mode, host, int(port)
        self.serial_port, self.baudrate, self.device_id = serial_port, int(baudrate), int(device_id)
        self.setpoint_address, self.measured_address = int(setpoint_address), int(measured_address)
        self.measured_kind, self.scale, self.n_channels = measured_kind, float(scale), int(n_channels)
        self.timeout_s = float(timeout_s)
        self._client = None
        self.stats = dict(frames_sent=0, errors=0)

    def open(self):
        from pymodbus.client import ModbusSerialClient, ModbusTcpClient
        if self.mode == 'tcp':
            client = ModbusTcpClient(self.host, port=self.port, timeout=self.timeout_s, retries=1)
            where = f'{self.host}:{self.port}'
        else:
            client = ModbusSerialClient(self.serial_port, baudrate=self.baudrate,
                                        timeout=self.timeout_s, retries=1)
            where = self.serial_port
        if not client.connect():
            raise TransportError(f'modbus transport: cannot connect to {where}')
        self._client = client

    def close(self):
        if self._client is not None:
            self._client.close()
            self._client = None

    def write_setpoints(self, kpa):
        from pymodbus.exceptions import ConnectionException, ModbusException
        try:
            return self._write(kpa)
        except (ConnectionException, OSError) as e:         # the server is gone, not just refusing
            self.stats['errors'] += 1
            self.close()
            raise LinkLost(f'modbus transport: lost {self.host or self.serial_port}: {e}') from e
        except ModbusException as e:
            self.stats['errors'] += 1
            raise TransportError(f'modbus transport: device {self.device_id}: {e}') from e

    def _write(self, kpa):
        if self._client is None:
            raise TransportError('modbus transport: write before open')
        kpa = np.asarray(kpa, dtype=float)
        if kpa.shape != (self.n_channels,):
            raise ValueError(f'modbus transport: {kpa.shape} setpoints, expected ({self.n_channels},)')
        regs = [int(round(v * self.scale)) for v in kpa]
        if any(not 0 <= r <= 0xFFFF for r in regs):
            raise ValueError(f'modbus transport: setpoints {kpa} kPa do not fit uint16 at scale {self.scale}')
        rr = self._client.write_registers(self.setpoint_address, regs, device_id=self.device_id)
        self.stats['frames_sent'] += 1
        if rr.isError():
            self.stats['errors'] += 1
            raise TransportError(f'modbus transport: writing holding registers {self.setpoint_address}.. '
                                 f'failed: {rr}')
        if self.measured_kind == 'none':
            return None
        read = (self._client.read_input_registers if self.measured_kind == 'input'
                else self._client.read_holding_registers)
        rr = read(self.measured_address, count=self.n_channels, device_id=self.device_id)
        if rr.isError():
            self.stats['errors'] += 1
            raise TransportError(f'modbus transport: reading {self.measured_kind} registers '
                                 f'{self.measured_address}.. failed: {rr}')
        return np.asarray(rr.registers[:self.n_channels], dtype=float) / self.scale
