"""The mtc backend against the SDK's conventions as its users document them (test/fake_libmtc.c):
1-based template indices, Marker_NameGet's returned length, the conjugate quaternion, the
streaming mode read back, the device clock's drift; the udp backend's source filter; the tracker
as a lifecycle node."""
import math
import socket
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.qos import qos_profile_sensor_data

from chordata_driver.mtc_backend import MTCError, MtcTrackerBackend
from chordata_driver.settings import TrackerSettings, build_tracker
from chordata_driver.tracker_core import WARN, ClockMapper, RigidTransform, TrackerCore, quat_to_matrix
from chordata_driver.udp_backend import UdpTrackerBackend, format_datagram
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_common.settings import from_flat
from dkmpc_testing import node_params as params
from dkmpc_testing import spin_both

TIP_OFFSET_MM = np.array([20.0, -10.0, 35.0])          # tip in the marker frame
PIVOT_MM = np.array([15.0, -30.0, 420.0])              # where the tip stays, camera frame


def axis_angle_quat(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    h = math.radians(deg) / 2
    return np.array([*(a * math.sin(h)), math.cos(h)])


def pivot_path():
    """The marker turns (up to 60 deg, about a tilted axis) about the tip, which stays at PIVOT_MM."""
    rows = []
    for i in range(12):
        q = axis_angle_quat([1.0, 0.5, 0.2], 5.0 * i)
        origin = PIVOT_MM - quat_to_matrix(q) @ TIP_OFFSET_MM
        rows.append((0.01 * i, *origin, *q, 1))
    return rows


def read(be, n):
    be.open()
    try:
        return [be.read_frame() for _ in range(n)]
    finally:
        be.close()


# --- templates and names -------------------------------------------------------------------------

@pytest.mark.parametrize('sdk_base', ['1', '0'])
def test_template_lookup_finds_the_marker_whichever_base_the_sdk_counts_from(libmtc, mtc_camera, tmp_path, monkeypatch,
                                                                              sdk_base):
    """The fake counts templates from 1 (IGSTK's fix); 'auto' also copes with a 0-based SDK. A loop
    from 0 that checks every call (the old _find_marker) fails on the 1-based SDK at index 0."""
    monkeypatch.setenv('FAKE_MTC_TEMPLATE_BASE', sdk_base)
    dirs = mtc_camera(pivot_path(), markers=('base', 'probe', 'tip'))
    be = MtcTrackerBackend(libmtc, *dirs, 'tip')
    f = read(be, 1)[0]
    assert f.position_mm[0] == pytest.approx(pivot_path()[0][1] + 200.0)     # the third template
    last = {'1': 3, '0': 2}[sdk_base]
    assert be.info['template_index'] == f'{last} of 3 (template_index_base auto)'
    wrong = {'1': '0', '0': '1'}[sdk_base]                                      # told the other base
    with pytest.raises(MTCError, match='Markers_TemplateItemGet failed with code 18'):
        read(MtcTrackerBackend(libmtc, *dirs, 'base', template_index_base=wrong), 1)


def test_marker_names_are_the_returned_count_of_characters(libmtc, mtc_camera, tmp_path):
    """Marker_NameGet promises the characters and their count, no NUL: reading the buffer up to a
    NUL gives 'tip????'."""
    dirs = mtc_camera(pivot_path(), markers=('a_long_marker_name', 'tip'))
    be = MtcTrackerBackend(libmtc, *dirs, 'tip')
    assert read(be, 1)[0].seen
    with pytest.raises(MTCError, match=r"marker 'tap' is not among the templates .*\['a_long_marker_name', 'tip'\]"):
        read(MtcTrackerBackend(libmtc, *dirs, 'tap'), 1)


# --- orientation -----------------------------------------------------------------------------------

def test_a_turning_marker_with_a_tip_offset_keeps_the_tip_still(libmtc, mtc_camera, tmp_path):
    """The marker turns up to 55 deg about the tip: with the SDK's conjugate quaternion turned the
    right way round the published tip does not move; read as it comes it wanders by centimetres."""
    rows = pivot_path()
    dirs = mtc_camera(rows)
    cal = RigidTransform([0.0, 0.0, 0.8], [1.0, 0.0, 0.0, 0.0])               # camera below the arm
    pivot_base = cal.apply(PIVOT_MM / 1000.0)
    tips = {}
    for rotation in ('conjugate', 'as_read'):
        frames = read(MtcTrackerBackend(libmtc, *dirs, 'tip', rotation=rotation), len(rows))
        core = TrackerCore(cal, ClockMapper('arrival'), tip_offset_m=TIP_OFFSET_MM / 1000.0)
        tips[rotation] = [core.process(f, 0.0) for f in frames]
    for s, row in zip(tips['conjugate'], rows):
        assert s.position_m == pytest.approx(pivot_base, abs=1e-6)
        q_true_base = cal.rotate_quat(row[4:8])
        assert abs(np.dot(s.orientation_xyzw, q_true_base)) == pytest.approx(1.0, abs=1e-9)
    wander = max(np.linalg.norm(s.position_m - pivot_base) for s in tips['as_read'])
    assert wander > 0.02


# --- streaming mode ------------------------------------------------------------------------------

def test_streaming_mode_is_read_back_and_reported(libmtc, mtc_camera, tmp_path, monkeypatch):
    dirs = mtc_camera(pivot_path())
    monkeypatch.setenv('FAKE_MTC_MODE', '2,3,1')                              # the camera's own mode
    be = MtcTrackerBackend(libmtc, *dirs, 'tip')                              # default: nothing set
    read(be, 1)
    assert be.info['streaming_mode'] == '[2, 3, 1]'
    be = MtcTrackerBackend(libmtc, *dirs, 'tip', streaming_mode=(3, 3, 2))
    read(be, 1)
    assert be.info['streaming_mode'] == '[3, 3, 2]'
    assert be.diagnostics()['streaming_mode'] == '[3, 3, 2]'
    monkeypatch.setenv('FAKE_MTC_MODE_STICKY', '1')                           # OK, but nothing changed
    with pytest.raises(MTCError, match=r'returned OK but the camera runs \[2, 3, 1\]'):
        read(MtcTrackerBackend(libmtc, *dirs, 'tip', streaming_mode=(3, 3, 2)), 1)


# --- device clock --------------------------------------------------------------------------------

@pytest.mark.slow
def test_device_clock_drift_is_reported_and_warned_in_device_mode(libmtc, mtc_camera, tmp_path, monkeypatch):
    """A device clock 5 % fast: clock_drift_ppm shows it; in mode device the stamps drift and
    /diagnostics warns; the default mode for mtc is arrival (host time)."""
    monkeypatch.setenv('FAKE_MTC_DRIFT_PPM', '50000')
    rows = [(0.05 * i, 0.0, 0.0, 400.0, 0, 0, 0, 1, 1) for i in range(10)]
    dirs = mtc_camera(rows)
    be = MtcTrackerBackend(libmtc, *dirs, 'tip')
    be.open()
    try:
        core = TrackerCore(RigidTransform([0, 0, 0], [0, 0, 0, 1]), ClockMapper('device', be.epoch_s))
        for _ in range(50):                                                   # 2.5 s at 20 Hz
            core.process(be.read_frame(), time.time())
    finally:
        be.close()
    d = core.diagnostics(time.time())
    assert d['clock_drift_ppm'] == pytest.approx(-50000, abs=5000), d
    assert d['clock_moved_ms'] < -40, d
    level, msg, _ = core.report(time.time())
    assert level == WARN and 'device clock moved' in msg and 'clock.mode arrival' in msg, msg
    s = from_flat(TrackerSettings, {'backend': 'mtc', 'mtc.library': '/x.so', 'mtc.calibration_dir': str(tmp_path),
                                    'mtc.marker_dir': str(tmp_path), 'mtc.marker_name': 'tip',
                                    'calibration.translation_m': [0.0, 0.0, 0.0],
                                    'calibration.rotation_xyzw': [0.0, 0.0, 0.0, 1.0]})
    assert build_tracker(s)[1].clock.mode == 'arrival'
    s.backend = 'udp'
    assert build_tracker(s)[1].clock.mode == 'device'


# --- udp sources ---------------------------------------------------------------------------------

def test_udp_accepts_only_the_allowed_sources_and_counts_the_rest():
    be = UdpTrackerBackend('127.0.0.1', 0)                                    # default: 127.0.0.1 only
    be.open()
    good = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(('127.0.0.2', 0))                                               # another sender
    try:
        other.sendto(format_datagram(1.0, [0.0, 0.0, 0.9]), ('127.0.0.1', be.port))
        good.sendto(format_datagram(2.0, [0.0, 0.0, 0.1]), ('127.0.0.1', be.port))
        other.sendto(format_datagram(3.0, [0.0, 0.0, 0.9]), ('127.0.0.1', be.port))
        f = be.read_frame(2.0)
        assert be.read_frame(0.1) is None
    finally:
        good.close(), other.close(), be.close()
    assert f.time_s == 2.0
    assert be.info['rejected_source'] == 2 and be.info['last_rejected_source'] == '127.0.0.2'
    assert be.stats == {'datagrams': 3, 'malformed': 0}
    assert UdpTrackerBackend('127.0.0.1', 0, ['127.0.0.0/8']).accepts('127.0.0.2')
    with pytest.raises(ValueError, match="udp.allowed_sources: 'lab-pc' is not an IP address"):
        UdpTrackerBackend('127.0.0.1', 0, ['lab-pc'])


# --- lifecycle -----------------------------------------------------------------------------------

@pytest.mark.slow
def test_tracker_lifecycle_configure_reads_activate_publishes(ros_node):
    from chordata_driver.tracker_node import TrackerNode
    node = TrackerNode(context=ros_node.context, parameter_overrides=params(
        backend='udp', udp__port=0, autostart=False, diagnostics_period_s=0.1,
        calibration__translation_m=[0.0, 0.0, 0.0], calibration__rotation_xyzw=[0.0, 0.0, 0.0, 1.0]))
    tips, diags = [], []
    ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), tips.append, qos_profile_sensor_data)
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    name = 'chordata_driver: tracker'
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(k):
        tx.sendto(format_datagram(time.time(), [0.0, 0.0, 0.3 + 0.001 * k]), ('127.0.0.1', node.backend.port))

    def diag():
        return diags and cv.diagnostic_values(diags[-1], name)
    try:
        assert not node.opened and node.backend._sock is None                 # nothing bound yet
        assert spin_both(ros_node, node, lambda: diag() and diags[-1].status[0].message.startswith('unconfigured'), 5)
        node.trigger_configure()
        assert node.opened and not node.active
        assert spin_both(ros_node, node, lambda: node.tip_pub.get_subscription_count() > 0, 10.0)
        for k in range(3):
            send(k)
        assert spin_both(ros_node, node, lambda: diag() and diag().get('frames') == '3', 5)
        st = cv.diagnostic_status(diags[-1], name)
        assert cv.diagnostic_level(st) == WARN and 'inactive' in st.message and diag()['active'] == 'False'
        assert tips == []                                                      # inactive: nothing
        node.trigger_activate()
        send(3)
        assert spin_both(ros_node, node, lambda: len(tips) == 1, 5)
        assert tips[0].point.z == pytest.approx(0.303)
        node.trigger_deactivate()
        send(4)
        assert spin_both(ros_node, node, lambda: diag() and diag().get('frames') == '5', 5)
        spin_both(ros_node, node, lambda: False, 0.2)
        assert len(tips) == 1
        node.trigger_cleanup()
        assert not node.opened
        node.trigger_configure()                                               # again: a new backend
        node.trigger_activate()
        send(5)
        assert spin_both(ros_node, node, lambda: len(tips) == 2, 5)
    finally:
        tx.close()
        node.on_exit()
        node.destroy_node()
