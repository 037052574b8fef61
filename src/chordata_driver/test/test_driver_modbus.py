"""The modbus backend against pymodbus's own server on loopback (a stand-in valve controller)."""
import asyncio
import socket
import threading

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient
from pymodbus.server import ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from chordata_driver.valve_core import ValveLimits, ValveSafetyCore
from chordata_driver.valve_driver import ValveDriver
from chordata_driver.valve_modbus import ModbusTransport
from chordata_driver.valve_transports import TransportError
from dkmpc_common.conversions import ERROR, WARN

DEVICE_ID = 3
SETPOINTS_AT, MEASURED_AT = 10, 40
MEASURED = [1234 + k for k in range(9)]          # 12.34 kPa .. in input registers


def free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class ModbusServer:
    """pymodbus's TCP server on loopback in a thread; stop() and start() again on the same port."""

    def __init__(self, port, holding_init=0):
        self.port, self.holding_init = port, holding_init
        self.thread = None

    def start(self):
        regs = lambda values: [SimData(0, count=100, values=values, datatype=DataType.REGISTERS)]
        ir = [0] * 100
        ir[MEASURED_AT:MEASURED_AT + 9] = MEASURED
        device = SimDevice(DEVICE_ID, simdata=([SimData(0, count=16, values=False, datatype=DataType.BITS)],
                                               [SimData(0, count=16, values=False, datatype=DataType.BITS)],
                                               regs(self.holding_init), regs(ir)))
        self.loop = asyncio.new_event_loop()
        ready, holder = threading.Event(), {}

        async def serve():
            holder['srv'] = ModbusTcpServer(device, address=('127.0.0.1', self.port))
            ready.set()
            await holder['srv'].serve_forever()

        def run():
            asyncio.set_event_loop(self.loop)
            self.loop.run_until_complete(serve())

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()
        assert ready.wait(10)
        self.srv = holder['srv']
        client = ModbusTcpClient('127.0.0.1', port=self.port, timeout=2)
        for _ in range(100):                     # until the server listens
            if client.connect():
                break
            threading.Event().wait(0.05)
        return client

    def stop(self):
        asyncio.run_coroutine_threadsafe(self.srv.shutdown(), self.loop).result(timeout=10)
        self.thread.join(timeout=10)


@pytest.fixture
def server():
    srv = ModbusServer(free_port())
    client = srv.start()
    yield srv.port, client
    client.close()
    srv.stop()


def holding(client, n=9):
    rr = client.read_holding_registers(SETPOINTS_AT, count=n, device_id=DEVICE_ID)
    assert not rr.isError(), rr
    return rr.registers


def transport(port, **kw):
    return ModbusTransport('tcp', '127.0.0.1', port, device_id=kw.pop('device_id', DEVICE_ID),
                           setpoint_address=SETPOINTS_AT, measured_address=MEASURED_AT, scale=100.0,
                           timeout_s=kw.pop('timeout_s', 1.0), **kw)


def test_setpoints_land_in_holding_registers_and_measured_come_back(server):
    port, client = server
    tr = transport(port)
    tr.open()
    try:
        measured = tr.write_setpoints(np.array([0.0, 1.5, 40.0, 12.345, 5, 6, 7, 8, 9]))
        assert holding(client) == [0, 150, 4000, 1234, 500, 600, 700, 800, 900]
        assert measured == pytest.approx(np.array(MEASURED) / 100.0)
        tr.vent()
        assert holding(client) == [0] * 9
    finally:
        tr.close()


def test_the_driver_through_modbus_stays_within_limits(server):
    port, client = server
    d = ValveDriver(ValveSafetyCore(ValveLimits.uniform(9, 0.0, 25.0, max_rate_kpa_s=1e6)),
                    transport(port, measured_kind='none'))
    d.open()
    d.activate()
    try:
        d.command([100.0] * 4 + [float('nan')] * 5, 0.0)               # rejected whole
        d.tick(0.0)
        assert holding(client) == [0] * 9
        d.command([100.0, -5.0, 10.0, 0, 0, 0, 0, 0, 1e9], 0.01)
        s = d.tick(0.02)
        assert s.measured_kpa is None
        assert holding(client) == [2500, 0, 1000, 0, 0, 0, 0, 0, 2500]
        d.deactivate()
        assert holding(client) == [0] * 9
    finally:
        d.close()


def test_modbus_errors_name_the_problem(server):
    port, _ = server
    tr = transport(port, device_id=DEVICE_ID + 1, timeout_s=0.3)
    tr.open()
    try:
        with pytest.raises(TransportError, match='modbus transport: (device 4|writing holding registers 10)'):
            tr.write_setpoints(np.zeros(9))
    finally:
        tr.close()
    with pytest.raises(TransportError, match='cannot connect to 127.0.0.1'):
        ModbusTransport('tcp', '127.0.0.1', free_port(), timeout_s=0.2).open()
    with pytest.raises(ValueError, match='modbus.host is required'):
        ModbusTransport('tcp', '')
    with pytest.raises(ValueError, match='modbus.serial_port is required'):
        ModbusTransport('rtu')


class LoggingModbus(ModbusTransport):
    """Records every write: what the device was told, in order."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.log = []

    def write_setpoints(self, kpa):
        self.log.append(np.asarray(kpa, dtype=float).copy())
        return super().write_setpoints(kpa)


def test_the_driver_survives_the_controller_going_away():
    """The Modbus server stops mid-run: vented and reported; it comes back: vent first, then only
    vents until a new command."""
    port = free_port()
    first = ModbusServer(port)
    client = first.start()
    srv = ModbusServer(port, holding_init=0xBEEF)            # the controller as it will come back
    tr = LoggingModbus('tcp', '127.0.0.1', port, device_id=DEVICE_ID, setpoint_address=SETPOINTS_AT,
                       measured_address=MEASURED_AT, measured_kind='none', timeout_s=0.3)
    d = ValveDriver(ValveSafetyCore(ValveLimits.uniform(9, 0.0, 40.0, max_rate_kpa_s=1e6, watchdog_timeout_s=60)),
                    tr, reconnect_interval_s=0.05)
    d.open()
    d.activate()
    try:
        d.command([10.0] * 9, 0.0)
        d.tick(0.0)
        d.tick(0.01)
        assert holding(client) == [1000] * 9
        client.close()
        first.stop()
        s = d.tick(0.02)
        assert d.link_down_since == 0.02 and s.vented and np.all(s.setpoints_kpa == 0)
        assert s.status.startswith('link down since t=0.020 s')
        level, msg, values = d.report()
        assert level == ERROR and msg.startswith('link down since t=0.020 s') and values['link'] != 'up', msg
        assert not d.command([20.0] * 9, 0.03).accepted                      # refused while gone
        n = len(tr.log)
        for k in range(3):
            d.tick(0.1 + 0.1 * k)                                           # reconnecting: refused
        assert len(tr.log) == n and d.counters['reconnects'] == 0
        client = srv.start()
        assert holding(client) == [0xBEEF] * 9
        for k in range(4):
            d.tick(0.5 + 0.1 * k)
        assert d.counters['reconnects'] == 1 and d.diagnostics()['link'] == 'up'
        assert all(np.all(w == 0) for w in tr.log[n:]) and len(tr.log) > n + 1    # a vent, then vents
        assert holding(client) == [0] * 9
        level, msg, _ = d.report()
        assert level == WARN and 'link restored (reconnects: 1)' in msg, msg
        d.command([10.0] * 9, 1.0)                                          # a new command: resumes
        d.tick(1.01)
        assert holding(client) == [1000] * 9
    finally:
        d.close()
        client.close()
        for s in (first, srv):
            if s.thread is not None and s.thread.is_alive():
                s.stop()
