"""The Modbus TCP/RTU valve transport (pymodbus; no rclpy): setpoints to holding registers."""
import numpy as np

from chordata_driver.valve_transports import LinkLost, TransportError, ValveTransport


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
