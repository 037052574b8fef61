"""Valve devices for the driver's tests: the Python model (FakeValveMCU) and the firmware's host build."""
import shutil
from pathlib import Path

import pytest

from chordata_driver.testing import host_firmware
from chordata_driver.testing.fake_valve_mcu import FakeValveMCU
from chordata_driver.testing.wire_faults import FaultyWire

HERE = Path(__file__).resolve().parent
FIRMWARE_DIR = HERE.parent / 'firmware'
FIRMWARE_WATCHDOG_S = 0.3          # -DWATCHDOG_MS=300 for the host build (the board's default: 500 ms)


@pytest.fixture(scope='session')
def firmware_exe(tmp_path_factory):
    """firmware/chordata_valves compiled with g++ against firmware/host, once per session."""
    if shutil.which('g++') is None:
        pytest.skip('g++ not found: the firmware host build needs a C++ compiler (apt install g++)')
    exe = tmp_path_factory.mktemp('firmware') / 'chordata_valves_host'
    return host_firmware.build(FIRMWARE_DIR, exe, defines=[f'WATCHDOG_MS={int(FIRMWARE_WATCHDOG_S * 1000)}UL'])


@pytest.fixture(scope='session')
def libmtc(tmp_path_factory):
    """test/fake_libmtc.c built as a shared library (the tracker's mtc backend loads it as libMTC.so)."""
    import subprocess
    gcc = shutil.which('gcc') or shutil.which('cc')
    assert gcc, 'a C compiler is needed to build the fake libMTC.so'
    out = tmp_path_factory.mktemp('mtc') / 'libMTC.so'
    subprocess.run([gcc, '-shared', '-fPIC', '-O1', '-o', str(out), str(HERE / 'fake_libmtc.c')], check=True)
    return str(out)


@pytest.fixture
def mtc_camera(tmp_path):
    """make(rows, markers=('tip',)) -> (calibration dir, marker dir) as test/fake_libmtc.c reads them:
    rows (t, x_mm, y_mm, z_mm, qx, qy, qz, qw, seen) are the frames it replays."""
    def make(rows, markers=('tip',)):
        calib, mk = tmp_path / 'calib', tmp_path / 'markers'
        calib.mkdir(), mk.mkdir()
        (calib / 'HXC_23901514.calib').write_text('calibration')
        (calib / 'fake_path.txt').write_text('\n'.join(' '.join(map(str, r)) for r in rows) + '\n')
        for m in markers:
            (mk / m).write_text('template')
        return str(calib), str(mk)
    return make


class _Device:
    """A started device (and the fault wire in front of it); `port` is where the driver connects."""

    def __init__(self, device, wire=None):
        self.device, self.wire = device, wire
        self.port = (wire or device).port
        self.watchdog_s = getattr(device, 'watchdog_s', FIRMWARE_WATCHDOG_S)

    def snapshot(self):
        return (self.wire or self.device).snapshot()

    def stop(self):
        for d in (self.wire, self.device):
            if d is not None:
                d.__exit__(None, None, None)


@pytest.fixture(params=['fake', 'firmware'])
def valve_device(request):
    """make(faults=None, **fake_kw) -> a started device on a pty, stopped at teardown.

    'fake': FakeValveMCU (kwargs as its own; faults injected by it); 'firmware': the host build of
    the firmware (40 kPa limit, watchdog FIRMWARE_WATCHDOG_S), faults injected by a FaultyWire.
    """
    stack = []

    def make(faults=None, **kw):
        if request.param == 'fake':
            dev = FakeValveMCU(faults=faults, watchdog_s=kw.pop('watchdog_s', 0.5), **kw).start()
            stack.append(dev)
            return _Device(dev)
        dev = host_firmware.HostFirmware(request.getfixturevalue('firmware_exe')).start()
        stack.append(dev)
        wire = None
        if faults is not None:
            wire = FaultyWire(dev, faults).__enter__()
            stack.append(wire)
        return _Device(dev, wire)

    make.kind = request.param
    yield make
    for d in reversed(stack):
        d.__exit__(None, None, None)
