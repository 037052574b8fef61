"""Message <-> numpy: one stamp convention, rclpy and rosbags messages built by the same code."""
import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from dkmpc_common import conversions as cv
from dkmpc_model.data.bag_io import typestore

BAG = typestore()
T_NS = 1_797_292_997_123_456_789          # an epoch-like stamp that float seconds cannot hold exactly


def test_stamps_are_exact_nanoseconds():
    t = cv.time_msg(T_NS)
    assert (t.sec, t.nanosec) == (1_797_292_997, 123_456_789)
    assert cv.time_to_ns(t) == T_NS
    msg = cv.point_stamped([0.0, 0.1, 0.4], T_NS, 'chordata_base')
    assert cv.stamp_ns(msg) == T_NS and msg.header.frame_id == 'chordata_base'
    assert cv.stamp_s(msg) == pytest.approx(T_NS * 1e-9, abs=1e-6)
    assert cv.to_ns(1.5) == 1_500_000_000 and cv.stamp_ns(object()) is None


@pytest.mark.parametrize('build', [
    lambda types: cv.point_stamped([0.01, -0.02, 0.45], T_NS, 'chordata_base', types=types),
    lambda types: cv.pressure_command(np.arange(9.0) * 4.5, T_NS, types=types),
    lambda types: cv.pressure_state([1.0] * 9, [2.0] * 9, T_NS, True, 'vented: watchdog', types=types),
    lambda types: cv.pose_stamped([0.0, 0.0, 0.4], [0.0, 0.0, 0.6, 0.8], T_NS, 'cam', types=types),
    lambda types: cv.path([1.0, 1.05], [[0.0, 0.0, 0.44], [0.01, 0.0, 0.44]], T_NS, 'chordata_base', types=types),
])
def test_rclpy_and_rosbags_messages_carry_the_same_bytes(build):
    ours, bag = build(None), build(BAG.types)
    # rclpy leaves CDR padding uninitialised: compare after a round trip through rosbags (zero padding)
    typ = bag.__msgtype__
    assert bytes(BAG.serialize_cdr(BAG.deserialize_cdr(serialize_message(ours), typ), typ)) == \
        bytes(BAG.serialize_cdr(bag, typ))


def test_pressure_state_without_measurements_is_nan():
    msg = cv.pressure_state(None, [1.0, 2.0], T_NS)
    assert all(math.isnan(v) for v in msg.pressures_kpa) and list(msg.setpoints_kpa) == [1.0, 2.0]
    assert msg.status == 'ok' and not msg.vented
    assert cv.command_to_array(cv.pressure_command([1, 2], 0)).tolist() == [1.0, 2.0]


def test_paths_round_trip_their_stamps():
    t = np.array([10.0, 10.05, 10.1])
    xyz = np.array([[0.0, 0.0, 0.44], [0.01, 0.0, 0.44], [0.02, 0.01, 0.45]])
    t2, xyz2 = cv.path_to_arrays(cv.path(t, xyz, T_NS, 'chordata_base'))
    np.testing.assert_allclose(t2, t, atol=1e-9)
    np.testing.assert_array_equal(xyz2, xyz)


def test_points_to_and_from_arrays():
    from geometry_msgs.msg import Point
    xyz = np.array([[0.0, 0.1, 0.4], [0.02, -0.01, 0.43]])
    pts = cv.array_to_points(xyz)
    assert isinstance(pts[0], Point) and pts[1].y == -0.01
    np.testing.assert_array_equal(cv.points_to_array(pts), xyz)
    assert cv.points_to_array([]).shape == (0, 3)
    assert len(cv.array_to_points([1.0, 2.0, 3.0])) == 1
    with pytest.raises(ValueError, match=r'must be \(N, 3\)'):
        cv.array_to_points(np.zeros((2, 2)))
    with pytest.raises(ValueError, match='1 non-finite'):
        cv.array_to_points([[0.0, np.nan, 0.0]])
    assert math.isnan(cv.point_stamped([0.0, math.nan, 0.0], 0, 'b').point.y)    # a sample as measured


def test_diagnostics_levels_and_values():
    msg = cv.diagnostic_array('drv', 'hw', cv.WARN, 'link', {'a': 1, 'b': 'x'}, T_NS)
    st = cv.diagnostic_status(msg, 'drv')
    assert cv.diagnostic_level(st) == cv.WARN and st.hardware_id == 'hw'
    assert cv.diagnostic_values(msg, 'drv') == {'a': '1', 'b': 'x'} and cv.diagnostic_values(msg, 'x') == {}


@pytest.mark.parametrize('n', [0, 1, 2, 7, 3000])
@pytest.mark.parametrize('frame_id', ['', 'a', 'abc', 'abcdefg', 'chordata_base'])
def test_a_serialized_path_reads_in_place_as_its_deserialized_message(n, frame_id):
    from nav_msgs.msg import Path
    from rclpy.serialization import deserialize_message, serialize_message
    rng = np.random.default_rng(n)
    t = 1.7e9 + np.arange(n) * 0.05 + 0.0123 - (n == 2) * 2e9          # a negative second too
    raw = serialize_message(cv.path(t, rng.uniform(-0.1, 0.5, (n, 3)), T_NS, frame_id))
    got = cv.path_cdr_to_arrays(raw)
    want = cv.path_to_arrays(deserialize_message(raw, Path))
    assert got is not None
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    assert got[1].shape == (n, 3) and got[1].dtype == np.float64


def test_a_serialized_path_not_in_the_plain_layout_is_left_to_rclpy():
    from rclpy.serialization import serialize_message
    msg = cv.path(np.arange(4) * 0.1, np.zeros((4, 3)), T_NS, 'a')
    raw = serialize_message(msg)
    for cut in (1, 8, 30, 60):                     # truncated, down into the last pose
        assert cv.path_cdr_to_arrays(raw[:-cut]) is None, cut
    assert cv.path_cdr_to_arrays(b'\x00\x00\x00\x00' + raw[4:]) is None   # big-endian
    msg.poses[2].header.frame_id = 'abcdef'        # frame ids of different lengths: no single stride
    assert cv.path_cdr_to_arrays(serialize_message(msg)) is None
