"""The driver's documented safety and convention defaults, pinned by behaviour (README "Safety": the table).

Every node here is built the way a user starts it: the installed config/valves.yaml or
config/tracker.yaml as --params-file (rclpy parses it, the node declares its settings from the
dataclass), plus only the hardware values that have no default (backend, port, library, calibration).
The devices are the fakes at the hardware boundary: FakeValveMCU on a pty, test/fake_libmtc.c as
libMTC.so, UDP datagrams on loopback.  Where the documented behaviour is a matter of time, the node's
own driver or core is stepped with an injected clock (the times are arguments), never by sleeping.
A default changed consistently in the dataclass and the yaml makes one of these fail
(`./dkmpc bench mutants default`).
"""
import math
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import PointStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from chordata_driver.testing.fake_valve_mcu import FakeValveMCU
from chordata_driver.tracker_core import Frame
from chordata_driver.tracker_node import TrackerNode
from chordata_driver.udp_backend import format_datagram
from chordata_driver.valves_node import ValvesNode
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_msgs.msg import PressureCommand, PressureState
from dkmpc_testing import spin_both

RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)


def shipped(name):
    """The parameter file as a user gets it: install/chordata_driver/share/chordata_driver/config/NAME."""
    return str(Path(get_package_share_directory('chordata_driver')) / 'config' / name)


def ros_args(params_file, **params):
    """--ros-args --params-file FILE -p a.b:=v ... (a__b=v); values written as on a command line."""
    def text(v):
        if isinstance(v, bool):
            return 'true' if v else 'false'
        if isinstance(v, (list, tuple, np.ndarray)):
            return '[' + ', '.join(repr(float(x)) for x in v) + ']'
        return str(v)
    args = ['--ros-args', '--params-file', shipped(params_file)]
    for k, v in params.items():
        args += ['-p', f'{k.replace("__", ".")}:={text(v)}']
    return args


def wait_for(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


# --- valves ----------------------------------------------------------------------------------------

@pytest.fixture
def valves(ros_node):
    """make(**params) -> (ValvesNode from the shipped valves.yaml on a FakeValveMCU, the device)."""
    made = []

    def make(**params):
        dev = FakeValveMCU(watchdog_s=600.0).start()        # the board's own watchdog out of the way
        made.append(dev)
        node = ValvesNode(context=ros_node.context,
                          cli_args=ros_args('valves.yaml', backend='serial', serial__port=dev.port, **params))
        made.append(node)
        return node, dev

    yield make
    for x in reversed(made):
        if isinstance(x, ValvesNode):
            x.on_exit()
            x.destroy_node()
        else:
            x.stop()


def active(node):
    """configure + activate through the lifecycle; the node's own driver (stepped by the test's clock)."""
    node.trigger_configure()
    node.trigger_activate()
    assert node.driver is not None and node.driver.active, node.configure_error
    return node.driver


def device_last(dev):
    rec = dev.snapshot()[0]
    return rec[-1].kpa if rec else None


def test_valves_vent_after_the_documented_silence_and_not_before(valves):
    """watchdog_timeout_s 0.25 s: fed until 0.24 s after the last command, vented (0 kPa on the wire)
    at the first write after 0.25 s."""
    node, dev = valves()
    d = active(node)
    period = 1.0 / node.s.rate_hz                 # the node's write rate runs the watchdog
    t0 = 1000.0
    assert d.command([10.0] * 9, t0).accepted
    steps = [(k * period, d.tick(t0 + k * period)) for k in range(int(round(0.6 / period)) + 1)]
    fed = [s for age, s in steps if age <= 0.24 + 1e-9]
    silent = [s for age, s in steps if age >= 0.26 - 1e-9]
    assert fed and silent
    assert not any(s.vented for s in fed), [(round(a, 3), s.status) for a, s in steps]
    assert fed[-1].setpoints_kpa == pytest.approx([10.0] * 9)
    assert all(s.vented and not s.setpoints_kpa.any() for s in silent), [(round(a, 3), s.status) for a, s in steps]
    assert silent[0].status.startswith('vented: watchdog: no valid command for 0.26 s')
    assert d.core.counters['watchdog_trips'] == 1
    assert wait_for(lambda: device_last(dev) == (0.0,) * 9), dev.snapshot()[0][-3:]


def test_valves_clamp_to_the_documented_range(valves):
    """limits 0-40 kPa: a 55 kPa command puts 40.00 kPa on the wire, never more; 0 (or -5) brings the
    channels down to 0 kPa under control, not to a floor above it."""
    node, dev = valves()
    d = active(node)
    period, t = 1.0 / node.s.rate_hz, 1000.0
    out = []
    for _ in range(40):                           # 0.8 s: the ramp at 200 kPa/s reaches 40 in 0.2 s
        d.command([55.0] * 9, t)
        out.append(d.tick(t).setpoints_kpa)
        t += period
    assert max(s.max() for s in out) == pytest.approx(40.0) and out[-1] == pytest.approx([40.0] * 9)
    assert d.core.counters['clamped'] == 40 * 9
    assert wait_for(lambda: device_last(dev) == (40.0,) * 9), device_last(dev)
    for _ in range(40):
        d.command([0.0] * 4 + [-5.0] * 5, t)
        s = d.tick(t)
        t += period
    assert not s.vented and s.setpoints_kpa == pytest.approx([0.0] * 9)
    assert wait_for(lambda: device_last(dev) == (0.0,) * 9), device_last(dev)
    assert max(max(r.kpa) for r in dev.snapshot()[0]) == 40.0
    assert dev.snapshot()[1] == []                 # the device saw nothing above its own 40 kPa


def test_valves_refuse_limits_above_the_rated_pressure(valves):
    """rated_max_kpa 40 kPa: limits.max_kpa 40.5 stops the node at start, naming rated_max_kpa; 40 runs."""
    with pytest.raises(ValueError, match=r'limits.max_kpa \[40.5\] is above rated_max_kpa'):
        valves(limits__max_kpa=[40.5])
    node, _ = valves(limits__max_kpa=[40.0])
    assert active(node).core.limits.hi_kpa.max() == 40.0


def test_valves_ramp_at_the_documented_rate_and_a_stall_does_not_jump(valves):
    """max_rate_kpa_s 200: 4 kPa per 20 ms write, 40 kPa after 0.2 s; max_step_dt_s 0.1: after a
    1 s stall of the loop the setpoint moves 20 kPa, not all the way."""
    node, dev = valves()
    d = active(node)
    period, t = 1.0 / node.s.rate_hz, 1000.0
    d.tick(t)
    ramp = []
    for k in range(1, 14):
        d.command([40.0] * 9, t + (k - 0.5) * period)
        ramp.append(float(d.tick(t + k * period).setpoints_kpa[0]))
    assert ramp == pytest.approx([min(40.0, 200.0 * period * k) for k in range(1, 14)])
    assert ramp[9] == pytest.approx(40.0) and ramp[8] < 40.0          # 40 kPa at 0.2 s, not before
    t += 13 * period
    for _ in range(15):                             # back down to 0 kPa (ramped, not vented)
        d.command([0.0] * 9, t)
        s = d.tick(t)
        t += period
    assert not s.vented and not s.setpoints_kpa.any()
    t += 1.0                                        # the loop stalls for a second
    d.command([40.0] * 9, t)
    assert d.tick(t).setpoints_kpa == pytest.approx([20.0] * 9)   # 200 kPa/s x 0.1 s
    assert wait_for(lambda: device_last(dev) == (20.0,) * 9), device_last(dev)


def test_valves_take_nine_channels(valves):
    """n_channels 9: a 9-value command drives the valves, an 8-value one is rejected whole."""
    node, dev = valves()
    d = active(node)
    v = d.command([5.0] * 8, 1000.0)
    assert not v.accepted and v.reason == 'rejected: 8 channels, expected 9'
    assert d.command([5.0] * 9, 1000.0).accepted
    d.tick(1000.0)
    assert d.tick(1000.05).setpoints_kpa == pytest.approx([5.0] * 9)
    assert wait_for(lambda: device_last(dev) == (5.0,) * 9), device_last(dev)


def test_valves_wait_unconfigured_without_autostart():
    """autostart false: `ros2 run chordata_driver valves` with the shipped file opens no device and
    drives nothing until the lifecycle services configure and activate it (make_node is the node's
    main)."""
    import rclpy

    from chordata_driver.valves_node import make_node
    with FakeValveMCU(watchdog_s=600.0) as dev:
        rclpy.init(args=ros_args('valves.yaml', backend='serial', serial__port=dev.port))
        try:
            node = make_node()
            try:
                assert node.driver is None                     # not configured: the port was never opened
                assert dev.snapshot()[0] == []
                node.trigger_configure()                       # what /valves/change_state configure does
                assert node.driver is not None and not node.driver.active
                assert wait_for(lambda: dev.snapshot()[0]) and dev.snapshot()[0][0].kpa == (0.0,) * 9
            finally:
                node.on_exit()
                node.destroy_node()
        finally:
            rclpy.shutdown()


def test_the_valves_read_commands_best_effort_and_write_their_state_reliable(ros_node, valves):
    """QoS of the streams (dkmpc_ros/qos.py): the valves read /chordata/pressure_cmd best effort (a
    best-effort writer reaches them: a reliable reader would not match it) and write
    /chordata/pressure_state reliable (a reliable reader, the recorder, gets it)."""
    node, dev = valves()
    active(node)
    states = []
    ros_node.create_subscription(PressureState, topics.resolved(topics.PRESSURE_STATE), states.append, RELIABLE)
    pub = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), BEST_EFFORT)
    assert spin_both(ros_node, node, lambda: pub.get_subscription_count() > 0, 10.0), \
        'the valves do not read a best-effort command stream'

    def applied():
        pub.publish(cv.pressure_command([12.0] * 9, time.time_ns()))
        return device_last(dev) == (12.0,) * 9 and any(list(s.setpoints_kpa) == [12.0] * 9 for s in states)
    assert spin_both(ros_node, node, applied, 10.0), (device_last(dev), len(states))
    readers = {i.node_name: i.qos_profile for i in ros_node.get_subscriptions_info_by_topic(topics.resolved(topics.PRESSURE_CMD))}
    writers = {i.node_name: i.qos_profile for i in ros_node.get_publishers_info_by_topic(topics.resolved(topics.PRESSURE_STATE))}
    assert readers['valves'].reliability == ReliabilityPolicy.BEST_EFFORT
    assert readers['valves'].durability == DurabilityPolicy.VOLATILE
    assert writers['valves'].reliability == ReliabilityPolicy.RELIABLE


# --- tracker -----------------------------------------------------------------------------------------

@pytest.fixture
def tracker(ros_node):
    """make(**params) -> TrackerNode from the shipped tracker.yaml (autostart as shipped unless given)."""
    made = []

    def make(**params):
        node = TrackerNode(context=ros_node.context, cli_args=ros_args('tracker.yaml', **params))
        made.append(node)
        return node

    yield make
    for node in reversed(made):
        node.on_exit()
        node.destroy_node()


IDENTITY = dict(calibration__translation_m=[0.0, 0.0, 0.0], calibration__rotation_xyzw=[0.0, 0.0, 0.0, 1.0])
# the README's example: a camera 0.8 m below the base looking up (180 deg about x)
BELOW = dict(calibration__translation_m=[0.0, 0.0, 0.8], calibration__rotation_xyzw=[1.0, 0.0, 0.0, 0.0])


def below_to_base(p_camera_m):
    """p_base = R p_camera + t for BELOW, written out: R = diag(1, -1, -1), t = (0, 0, 0.8)."""
    x, y, z = p_camera_m
    return np.array([x, -y, 0.8 - z])


def axis_angle_quat(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    h = math.radians(deg) / 2
    return np.array([*(a * math.sin(h)), math.cos(h)])


def rotate(q, v):
    """v turned by the unit quaternion q (x, y, z, w): v + 2 w (u x v) + 2 u x (u x v)."""
    u, w = np.asarray(q[:3], float), float(q[3])
    return v + 2 * w * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))


def fake_camera(mtc_camera, rows, markers=('tip',)):
    """The tracker's parameters for test/fake_libmtc.c replaying rows (conftest.mtc_camera)."""
    calib, mk = mtc_camera(rows, markers)
    return dict(mtc__calibration_dir=calib, mtc__marker_dir=mk, mtc__marker_name='tip')


def collect_tips(ros_node, node, n, timeout=10.0):
    tips = []
    ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), tips.append, RELIABLE)
    spin_both(ros_node, node, lambda: len(tips) >= n, timeout)
    return tips


def test_a_marker_turning_about_the_tip_gives_the_true_tip(ros_node, tracker, libmtc, mtc_camera):
    """mtc.rotation conjugate: the marker turns up to 55 deg about a fixed tip, with a tip offset; the
    published tip (metres, chordata_base) stays on the true tip.  The SDK reports millimetres."""
    offset_mm, pivot_mm = np.array([20.0, -10.0, 35.0]), np.array([15.0, -30.0, 420.0])
    rows = []
    for i in range(12):
        q = axis_angle_quat([1.0, 0.5, 0.2], 5.0 * i)           # marker -> camera, the true orientation
        rows.append((0.01 * i, *(pivot_mm - rotate(q, offset_mm)), *q, 1))
    node = tracker(backend='mtc', mtc__library=libmtc, tip_offset_m=offset_mm / 1000.0, **fake_camera(mtc_camera, rows),
                   **BELOW)
    tips = collect_tips(ros_node, node, 2 * len(rows))
    assert len(tips) >= 2 * len(rows), f'{len(tips)} tips published'
    true_tip = below_to_base(pivot_mm / 1000.0)                   # (0.015, 0.030, 0.380) m
    for m in tips:
        assert cv.point_to_array(m.point) == pytest.approx(true_tip, abs=1e-6)
        assert m.header.frame_id == 'chordata_base'


@pytest.mark.parametrize('sdk_base', ['1', '0'])
def test_the_tip_marker_is_found_whichever_base_the_sdk_counts_templates_from(ros_node, tracker, libmtc,
                                                                                mtc_camera, monkeypatch, sdk_base):
    """mtc.template_index_base auto: the marker named `tip`, the first of three templates, is found on
    an SDK that counts from 1 (IGSTK: index 0 refused) and on one that counts from 0 (the last index
    refused), so neither end may be skipped blindly.  The fake reports template k 100 k mm further
    along x: the tip's position shows the right one was taken."""
    monkeypatch.setenv('FAKE_MTC_TEMPLATE_BASE', sdk_base)
    rows = [(0.02 * i, 0.0, 0.0, 400.0, 0, 0, 0, 1, 1) for i in range(10)]
    node = tracker(backend='mtc', mtc__library=libmtc, **fake_camera(mtc_camera, rows, markers=('tip', 'tool', 'wand')),
                   **BELOW)
    tips = collect_tips(ros_node, node, 3)
    assert len(tips) >= 3
    for m in tips:
        assert cv.point_to_array(m.point) == pytest.approx(below_to_base([0.0, 0.0, 0.4]), abs=1e-9)


def udp_sender(host='127.0.0.1'):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    return s


def send_and_collect(ros_node, node, frames, sentinel=(0.0, 0.0, 0.45)):
    """Send (socket, xyz_m) frames, then the sentinel from loopback; the tips published up to it
    (UDP on loopback and the reliable stream keep the order)."""
    tips = []
    ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), tips.append, RELIABLE)
    assert spin_both(ros_node, node, lambda: node.tip_pub.get_subscription_count() > 0, 10.0)
    port = node.backend.port
    lo = udp_sender()
    try:
        for sock, xyz in frames:
            sock.sendto(format_datagram(time.time(), xyz), ('127.0.0.1', port))
        lo.sendto(format_datagram(time.time(), sentinel), ('127.0.0.1', port))
        done = lambda: tips and cv.point_to_array(tips[-1].point) == pytest.approx(sentinel)
        assert spin_both(ros_node, node, done, 10.0), [cv.point_to_array(m.point) for m in tips]
    finally:
        lo.close()
    return [tuple(np.round(cv.point_to_array(m.point), 9)) for m in tips[:-1]]


def test_tips_outside_the_plausible_box_are_not_published(ros_node, tracker):
    """plausible.min_m / max_m (-0.6, -0.6, -0.3) .. (0.6, 0.6, 0.8) m: a tip 1 cm inside each face is
    published (in metres, as sent over UDP), 1 cm outside is not, and /diagnostics counts it."""
    node = tracker(backend='udp', udp__port=0, **IDENTITY)
    inside = [(0.59, 0.0, 0.4), (-0.59, 0.0, 0.4), (0.0, 0.59, 0.4), (0.0, -0.59, 0.4), (0.0, 0.0, 0.79),
              (0.0, 0.0, -0.29)]
    outside = [(0.61, 0.0, 0.4), (-0.61, 0.0, 0.4), (0.0, 0.61, 0.4), (0.0, -0.61, 0.4), (0.0, 0.0, 0.81),
               (0.0, 0.0, -0.31)]
    lo = udp_sender()
    try:
        published = send_and_collect(ros_node, node, [(lo, p) for pair in zip(inside, outside) for p in pair])
    finally:
        lo.close()
    assert published == inside
    assert node.core.counters['implausible'] == len(outside)


def test_only_loopback_senders_are_heard(ros_node, tracker):
    """udp.allowed_sources [127.0.0.1]: a datagram from another address (127.0.0.2 here) is dropped
    unread and counted; the one from 127.0.0.1 is published."""
    node = tracker(backend='udp', udp__port=0, **IDENTITY)
    other = udp_sender('127.0.0.2')
    try:
        published = send_and_collect(ros_node, node, [(other, (0.0, 0.0, 0.3))])
    finally:
        other.close()
    assert published == []
    assert node.backend.info['rejected_source'] == 1 and node.backend.info['last_rejected_source'] == '127.0.0.2'


@pytest.mark.parametrize('backend, stamp', [('udp', 5.0), ('mtc', 1000.0)])
def test_frames_are_stamped_by_the_documented_clock(tracker, libmtc, mtc_camera, backend, stamp):
    """clock.mode auto: a UDP frame's t is Unix time (device), a MicronTracker frame is stamped on
    arrival (its clock drifts), minus clock.latency_s 0.  The node's core, stepped with a frame of
    device time 5 s arriving at host time 1000 s (autostart off: no reader thread)."""
    if backend == 'mtc':
        extra = dict(mtc__library=libmtc, **fake_camera(mtc_camera, [(0.0, 0.0, 0.0, 400.0, 0, 0, 0, 1, 1)]))
    else:
        extra = dict(udp__port=0)
    node = tracker(backend=backend, autostart=False, **IDENTITY, **extra)
    s = node.core.process(Frame(5.0, True, np.array([0.0, 0.0, 400.0])), 1000.0)
    assert s.stamp_s == pytest.approx(stamp, abs=1e-9)
    assert s.position_m == pytest.approx([0.0, 0.0, 0.4])


def test_diagnostics_say_no_frames_after_the_documented_silence(tracker):
    """stale_after_s 1.0 s: 0.95 s after the last frame /diagnostics still report the frame rate;
    after 1.05 s they say `no frames` (WARN) and 0 Hz.  The node's core with an injected clock."""
    node = tracker(backend='udp', udp__port=0, autostart=False, **IDENTITY)
    core = node.core
    for k in range(20):
        core.process(Frame(k * 0.05, True, np.array([0.0, 0.0, 400.0])), 1000.0 + k * 0.05)
    last = 1000.0 + 19 * 0.05
    level, msg, d = core.report(last + 0.95)
    assert level == cv.OK and d['frame_rate_hz'] == pytest.approx(20.0), msg
    level, msg, d = core.report(last + 1.05)
    assert (level, msg, d['frame_rate_hz']) == (cv.WARN, 'no frames', 0.0)
