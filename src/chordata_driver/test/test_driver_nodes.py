"""The two nodes in-process: parameters, lifecycle transitions, topics (no subprocesses)."""
import math
import socket
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.qos import qos_profile_sensor_data

from chordata_driver import serial_protocol as sp
from chordata_driver.settings import ValveSettings, build_valves
from chordata_driver.testing.fake_valve_mcu import FakeValveMCU
from chordata_driver.tracker_node import TrackerNode
from chordata_driver.udp_backend import format_datagram
from chordata_driver.valves_node import ValvesNode
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_common.settings import SettingsError, from_flat, validate
from dkmpc_msgs.msg import PressureCommand, PressureState
from dkmpc_testing import node_params as params
from dkmpc_testing import spin_both


def test_valve_settings_name_what_is_wrong():
    with pytest.raises(SettingsError, match='backend is required'):
        validate(ValveSettings())
    with pytest.raises(SettingsError, match="backend = 'can': choose one of serial, modbus, null"):
        from_flat(ValveSettings, {'backend': 'can'})
    with pytest.raises(SettingsError, match=r'serial.port is required \(backend serial\)'):
        from_flat(ValveSettings, {'backend': 'serial'})
    with pytest.raises(ValueError, match='modbus.host is required'):
        build_valves(from_flat(ValveSettings, {'backend': 'modbus'}))
    with pytest.raises(ValueError, match='limits.max_kpa has 2 values'):
        build_valves(from_flat(ValveSettings, {'backend': 'null', 'limits.max_kpa': [40.0, 30.0]}))
    d = build_valves(from_flat(ValveSettings, {'backend': 'null', 'limits.max_kpa': [40.0] * 8 + [20.0]}))
    assert d.core.limits.hi_kpa[-1] == 20.0 and d.core.limits.lo_kpa.tolist() == [0.0] * 9


def test_valves_lifecycle_on_the_device(ros_node, valve_device):
    dev = valve_device()
    node = ValvesNode(context=ros_node.context, parameter_overrides=params(
        backend='serial', serial__port=dev.port, serial__ack_timeout_s=0.2, rate_hz=50.0,
        watchdog_timeout_s=0.3, max_rate_kpa_s=1000.0, limits__max_kpa=[30.0]))
    try:
        states = []
        ros_node.create_subscription(PressureState, topics.resolved(topics.PRESSURE_STATE), states.append,
                                     qos_profile_sensor_data)
        pub = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), 5)
        node.trigger_configure()
        assert node.driver is not None and node.driver.opened
        assert spin_both(ros_node, node, lambda: dev.snapshot()[0], 5.0)
        assert dev.snapshot()[0][0].type == sp.VENT                # configure vents
        node.trigger_activate()
        assert spin_both(ros_node, node, lambda: pub.get_subscription_count() > 0, 10.0)

        def sent_target():
            pub.publish(cv.pressure_command([50.0] * 8 + [10.0], time.time_ns()))
            rec = dev.snapshot()[0]
            return (rec and rec[-1].kpa[0] == pytest.approx(30.0)
                    and any(not s.vented and s.setpoints_kpa[0] == 30.0 for s in states))
        assert spin_both(ros_node, node, sent_target, 10.0)
        rec = dev.snapshot()[0]
        assert rec[-1].kpa == pytest.approx((30.0,) * 8 + (10.0,))   # clamped to limits.max_kpa
        s = next(s for s in states if s.setpoints_kpa[0] == 30.0)
        assert s.status.startswith('ok') and all(math.isfinite(v) and v >= 0 for v in s.pressures_kpa)
        # no command: the watchdog vents after 0.3 s
        assert spin_both(ros_node, node, lambda: states and states[-1].vented
                         and 'watchdog' in states[-1].status, 5.0)
        assert dev.snapshot()[0][-1].kpa == (0.0,) * 9
        node.trigger_deactivate()
        n = len(dev.snapshot()[0])
        assert dev.snapshot()[0][-1].type == sp.VENT
        pub.publish(cv.pressure_command([5.0] * 9, time.time_ns()))
        spin_both(ros_node, node, lambda: False, 0.3)
        assert len(dev.snapshot()[0]) == n                           # inactive: nothing written
        assert node.driver.core.counters['rejected'] >= 1
        node.trigger_shutdown()
        assert not node.driver.opened
    finally:
        node.on_exit()
        node.destroy_node()
    _, violations, _ = dev.snapshot()
    assert violations == []


def test_valves_vent_on_lifecycle_shutdown_under_pressure(ros_node):
    """README: shutdown vents. Shut down straight from active with 12 kPa on every channel."""
    with FakeValveMCU() as dev:
        node = ValvesNode(context=ros_node.context, parameter_overrides=params(
            backend='serial', serial__port=dev.port, serial__ack_timeout_s=0.2, max_rate_kpa_s=1000.0,
            watchdog_timeout_s=5.0))
        try:
            pub = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), 5)
            node.trigger_configure()
            node.trigger_activate()
            assert spin_both(ros_node, node, lambda: pub.get_subscription_count() > 0, 10.0)

            def pressurised():
                pub.publish(cv.pressure_command([12.0] * 9, time.time_ns()))
                rec = dev.snapshot()[0]
                return rec and rec[-1].kpa == pytest.approx((12.0,) * 9)
            assert spin_both(ros_node, node, pressurised, 10.0)
            node.trigger_shutdown()
            rec = dev.snapshot()[0]
            assert rec[-1].type == sp.VENT and not node.driver.opened
            assert node.driver.core.vented and np.all(node.driver.core.setpoints == 0)
        finally:
            node.on_exit()
            node.destroy_node()


def test_a_stalled_valve_driver_does_not_vent_on_a_command_that_waits_in_its_queue(ros_node):
    """The process stalls past the watchdog timeout while a fresh command arrives: rclpy would run the
    tick before the subscription; the tick takes the waiting command first and does not vent."""
    node = ValvesNode(context=ros_node.context, parameter_overrides=params(
        backend='null', rate_hz=20.0, watchdog_timeout_s=0.2, max_rate_kpa_s=1000.0))
    try:
        pub = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), 5)
        node.trigger_configure()
        node.trigger_activate()
        assert spin_both(ros_node, node, lambda: pub.get_subscription_count() > 0, 10.0)
        core = node.driver.core
        pub.publish(cv.pressure_command([12.0] * 9, time.time_ns()))
        assert spin_both(ros_node, node, lambda: core.counters['accepted'] == 1, 5.0)
        for _ in range(3):
            pub.publish(cv.pressure_command([12.0] * 9, time.time_ns()))
            time.sleep(0.35)                               # the stall: nothing spins, the command waits
            assert spin_both(ros_node, node, lambda: core.counters['accepted'] > 1 and core.setpoints.any(), 5.0)
        assert core.counters['watchdog_trips'] == 0 and not core.vented, core.status
        time.sleep(0.35)                                   # no command at all: the watchdog still vents
        assert spin_both(ros_node, node, lambda: core.vented, 5.0) and core.counters['watchdog_trips'] == 1
    finally:
        node.on_exit()
        node.destroy_node()


def test_the_valve_state_writer_keeps_a_second_of_states_for_repairs(ros_node):
    """A reliable reader across a lossy link (the control host's recorder) gets a lost state repaired
    only while it is still in the writer's history: 1 s of the ticks and the writes per command."""
    for write_on_command, depth in ((True, 100), (False, 50)):
        node = ValvesNode(context=ros_node.context, parameter_overrides=params(
            backend='null', rate_hz=50.0, write_on_command=write_on_command))
        try:
            node.trigger_configure()
            assert node.state_pub.qos_profile.depth == depth
        finally:
            node.on_exit()
            node.destroy_node()


def test_valves_configure_fails_cleanly(ros_node):
    node = ValvesNode(context=ros_node.context, parameter_overrides=params(
        backend='serial', serial__port='/dev/nonexistent-valves'))
    try:
        node.trigger_configure()
        assert node.driver is None
    finally:
        node.destroy_node()


def test_tracker_publishes_calibrated_tip_pose_and_diagnostics(ros_node):
    node = TrackerNode(context=ros_node.context, parameter_overrides=params(
        backend='udp', udp__port=0, publish_pose=True, diagnostics_period_s=0.1,
        calibration__translation_m=[0.0, 0.0, 0.5],
        calibration__rotation_xyzw=[0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]))
    tips, poses, diags = [], [], []
    ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), tips.append, qos_profile_sensor_data)
    ros_node.create_subscription(PoseStamped, topics.resolved(topics.TIP_POSE), poses.append, qos_profile_sensor_data)
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert spin_both(ros_node, node, lambda: node.tip_pub.get_subscription_count() > 0, 10.0)
        t0 = time.time()
        for k in range(5):
            tx.sendto(format_datagram(t0 + 0.01 * k, [0.1, 0.0, 0.2], [0, 0, 0, 1]), ('127.0.0.1', node.backend.port))
        tx.sendto(format_datagram(t0 + 0.06), ('127.0.0.1', node.backend.port))
        tx.sendto(b'not a frame', ('127.0.0.1', node.backend.port))

        def done():
            v = diags and cv.diagnostic_values(diags[-1], 'chordata_driver: tracker')
            return len(tips) >= 5 and v and v['dropouts'] == '1' and v['malformed'] == '1'
        assert spin_both(ros_node, node, done, 10.0)
    finally:
        tx.close()
        node.on_exit()
        node.destroy_node()
    assert cv.point_to_array(tips[0].point) == pytest.approx([0.0, 0.1, 0.7])       # rotated +90 about z, shifted
    assert cv.stamp_s(tips[0]) == pytest.approx(t0, abs=1e-6)
    assert tips[0].header.frame_id == 'chordata_base'
    assert len(poses) >= 5 and poses[0].pose.orientation.z == pytest.approx(math.sin(math.pi / 4))
    assert np.isfinite(float(cv.diagnostic_values(diags[-1], 'chordata_driver: tracker')['latency_median_ms']))


@pytest.mark.slow
def test_tracker_does_not_publish_millimetres_as_metres(ros_node):
    """`t 0 0 450` (a MicronTracker's mm streamed as metres): nothing published, /diagnostics WARN
    naming the value and the mistake; then silence: 0 Hz, not the last frame rate."""
    node = TrackerNode(context=ros_node.context, parameter_overrides=params(
        backend='udp', udp__port=0, diagnostics_period_s=0.1, stale_after_s=0.5,
        calibration__translation_m=[0.0, 0.0, 0.0], calibration__rotation_xyzw=[0.0, 0.0, 0.0, 1.0]))
    tips, diags = [], []
    ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), tips.append, qos_profile_sensor_data)
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    name = 'chordata_driver: tracker'
    try:
        assert spin_both(ros_node, node, lambda: node.tip_pub.get_subscription_count() > 0, 10.0)
        t0 = time.time()
        for k in range(5):
            tx.sendto(f'{t0 + 0.01 * k} 0 0 450'.encode(), ('127.0.0.1', node.backend.port))

        def warned():
            return diags and cv.diagnostic_values(diags[-1], name).get('implausible') == '5'
        assert spin_both(ros_node, node, warned, 10.0)
        st = cv.diagnostic_status(diags[-1], name)
        assert cv.diagnostic_level(st) == cv.WARN, st.message
        assert '[0, 0, 450] m not published' in st.message and 'millimetres sent as metres?' in st.message
        assert cv.diagnostic_values(diags[-1], name)['last_implausible_m'] == '[0, 0, 450]'

        def silent():
            v = diags and cv.diagnostic_values(diags[-1], name)
            return v and cv.diagnostic_status(diags[-1], name).message == 'no frames' and v
        v = spin_both(ros_node, node, silent, 10.0) and silent()
        assert v and v['frame_rate_hz'] == '0.0', v
    finally:
        tx.close()
        node.on_exit()
        node.destroy_node()
    assert tips == []


def test_tracker_node_on_the_fake_libmtc(ros_node, tmp_path, libmtc):
    lib = libmtc
    calib, markers = tmp_path / 'calib', tmp_path / 'markers'
    calib.mkdir(), markers.mkdir()
    (calib / 'HXC_1.calib').write_text('')
    (markers / 'tip').write_text('')
    rows = [(0.05 * i, 10.0 * i, 0.0, 500.0, 0, 0, 0, 1, 0 if i == 2 else 1) for i in range(10)]
    (calib / 'fake_path.txt').write_text('\n'.join(' '.join(map(str, r)) for r in rows))
    node = TrackerNode(context=ros_node.context, parameter_overrides=params(
        backend='mtc', mtc__library=str(lib), mtc__calibration_dir=str(calib), mtc__marker_dir=str(markers),
        mtc__marker_name='tip', diagnostics_period_s=0.1, clock__mode='device',
        calibration__translation_m=[0.0, 0.0, 0.0], calibration__rotation_xyzw=[0.0, 0.0, 0.0, 1.0]))
    tips, diags = [], []
    ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), tips.append, qos_profile_sensor_data)
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    try:
        def done():
            v = diags and cv.diagnostic_values(diags[-1], 'chordata_driver: tracker')
            return len(tips) >= 12 and v and int(v['dropouts']) >= 1
        assert spin_both(ros_node, node, done, 20.0)
        epoch = node.backend.epoch_s
    finally:
        node.on_exit()
        node.destroy_node()
    by_time = {round(r[0], 6): r for r in rows}
    for m in tips:
        t = cv.stamp_s(m) - epoch
        r = by_time.get(round(t % 0.5, 6)) or by_time.get(round(t % 0.5 - 0.5, 6))
        assert r is not None and r[8] == 1, t                              # never an unseen frame
        assert cv.point_to_array(m.point) == pytest.approx([r[1] / 1000, 0.0, 0.5])


def test_the_plausible_box_changes_while_the_tracker_runs(ros_node):
    """plausible.max_m set on a running tracker judges the next frames; a box that is no box is refused
    and the running one stays; the calibration stays read-only, saying why."""
    from rclpy.parameter import Parameter
    node = TrackerNode(context=ros_node.context, parameter_overrides=params(
        backend='udp', udp__port=0, calibration__translation_m=[0.0, 0.0, 0.0],
        calibration__rotation_xyzw=[0.0, 0.0, 0.0, 1.0]))
    tips = []
    ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), tips.append, qos_profile_sensor_data)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    send = lambda z: tx.sendto(f'{time.time()} 0 0 {z}'.encode(), ('127.0.0.1', node.backend.port))
    try:
        assert spin_both(ros_node, node, lambda: node.tip_pub.get_subscription_count() > 0, 10.0)
        send(0.45)
        assert spin_both(ros_node, node, lambda: len(tips) == 1, 10.0)
        r = node.set_parameters([Parameter('plausible.max_m', value=[0.6, 0.6, 0.4])])[0]
        assert r.successful, r.reason
        send(0.45)                                   # now outside: not published
        assert spin_both(ros_node, node, lambda: node.core.counters['implausible'] == 1, 10.0)
        bad = node.set_parameters([Parameter('plausible.max_m', value=[0.6, 0.6, -0.5])])[0]
        assert not bad.successful and bad.reason == ('tracker: plausible.min_m [-0.6, -0.6, -0.3] must be below '
                                                     'plausible.max_m [0.6, 0.6, -0.5] on every axis')
        assert node.core.plausible.hi.tolist() == [0.6, 0.6, 0.4]
        ro = node.set_parameters([Parameter('calibration.translation_m', value=[0.0, 0.0, 0.1])])[0]
        assert not ro.successful and ro.reason.startswith('tracker: calibration.translation_m cannot change while')
        send(0.35)
        assert spin_both(ros_node, node, lambda: len(tips) == 2, 10.0)
        assert tips[-1].point.z == pytest.approx(0.35)
    finally:
        tx.close()
        node.on_exit()
        node.destroy_node()
