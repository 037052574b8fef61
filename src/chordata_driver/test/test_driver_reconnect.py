"""The serial device vanishes mid-run (USB unplugged: its pty closed, the udev symlink gone) and
comes back on another pty behind the same symlink: vented meanwhile, reported, then a vent first
and only vents until a new command. Against the Python model and the firmware's host build."""
import os

import numpy as np

from chordata_driver import serial_protocol as sp
from chordata_driver.valve_core import ValveLimits, ValveSafetyCore
from chordata_driver.valve_driver import ValveDriver
from chordata_driver.valve_transports import SerialTransport
from dkmpc_common.conversions import ERROR, WARN


def test_serial_device_unplugged_and_back(valve_device, tmp_path):
    link = tmp_path / 'chordata-valves'                    # what udev would make
    first = valve_device()
    os.symlink(first.port, link)
    d = ValveDriver(ValveSafetyCore(ValveLimits.uniform(9, 0.0, 40.0, max_rate_kpa_s=1e6, watchdog_timeout_s=60)),
                    SerialTransport(str(link), ack_timeout_s=0.2, retries=1), reconnect_interval_s=0.05)
    d.open()
    d.activate()
    try:
        d.command([12.0] * 9, 0.0)
        d.tick(0.0)
        d.tick(0.01)
        assert first.snapshot()[0][-1].kpa == tuple([12.0] * 9)
        first.stop()                                       # unplugged
        link.unlink()
        s = d.tick(0.02)
        assert d.link_down_since == 0.02 and s.vented and np.all(s.setpoints_kpa == 0), s
        assert s.status.startswith('link down since t=0.020 s')
        level, msg, values = d.report()
        assert level == ERROR and 'link down since t=0.020 s' in msg and 'lost' in msg, msg
        assert values['link'] == 'down since t=0.020 s' and values['reconnects'] == 0
        assert not d.command([20.0] * 9, 0.03).accepted     # a command while gone never applies
        for k in range(3):
            d.tick(0.1 + 0.1 * k)                          # nothing there: still down
        assert d.link_down_since == 0.02
        second = valve_device()                            # plugged in again, another pty
        os.symlink(second.port, link)
        for k in range(4):
            d.tick(0.5 + 0.1 * k)
        assert d.counters['reconnects'] == 1 and d.diagnostics()['link'] == 'up'
        rec = second.snapshot()[0]
        assert rec[0].type == sp.VENT and len(rec) >= 4, rec  # the first frame it hears: a vent
        assert all(r.kpa == (0.0,) * 9 for r in rec), rec     # and only vents until a new command
        level, msg, _ = d.report()
        assert level == WARN and 'link restored (reconnects: 1)' in msg, msg
        d.command([12.0] * 9, 1.0)
        d.tick(1.01)
        rec, violations, _ = second.snapshot()
        assert rec[-1].kpa == tuple([12.0] * 9) and violations == []
    finally:
        d.close()
