"""The mpc and reference nodes as processes over DDS: timeouts, NaN poses, latched paths, model id."""
import math
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

import dkmpc_testing
from dkmpc_common import topics

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


write_rbf_artifact = dkmpc_testing.write_rbf_artifact


class Recorder:
    def __init__(self, node):
        from dkmpc_msgs.msg import ControllerStatus, PressureCommand
        self.cmds, self.status = [], []
        node.create_subscription(PressureCommand, topics.resolved(topics.PRESSURE_CMD),
                                 lambda m: self.cmds.append(np.array(m.pressures_kpa)), RELIABLE)
        node.create_subscription(ControllerStatus, topics.resolved(topics.STATUS), lambda m: self.status.append(m), RELIABLE)


@pytest.mark.graph
def test_mpc_node_plans_vents_on_pose_timeout_counts_nans_and_checks_the_model_id(ros_node, launch, tmp_path):
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Path
    from std_msgs.msg import String

    from dkmpc_common import conversions as cv
    model = write_rbf_artifact(tmp_path / 'm.npz')
    # a fake encoder identity naming ANOTHER model id (latched, as the encoder node): the node must warn
    info_pub = ros_node.create_publisher(String, topics.resolved(topics.MODEL_INFO), LATCHED)
    info_pub.publish(String(data='{"model_id": "deep-000000000000", "loaded": true}'))
    rec = Recorder(ros_node)
    from diagnostic_msgs.msg import DiagnosticArray
    diags = []
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, RELIABLE)
    path_pub = ros_node.create_publisher(Path, topics.resolved(topics.REFERENCE), LATCHED)
    tip_pub = ros_node.create_publisher(PointStamped, topics.resolved(topics.TIP), qos_profile_sensor_data)
    now = lambda: ros_node.get_clock().now().nanoseconds * 1e-9
    t = now() + np.arange(0, 60, 0.5)
    xyz = np.tile([0.0, 0.0, 0.42], (len(t), 1))
    xyz[:, 0] = 0.02 * np.sin(0.3 * (t - t[0]))
    path_pub.publish(cv.path(t, xyz, cv.to_ns(now()), 'chordata_base'))
    proc = launch('dkmpc_controller', 'mpc', '--ros-args', '-p', f'model:={tmp_path / "m.npz"}',
                  '-p', 'pose_timeout_s:=0.5', '-p', 'on_pose_timeout:=vent', '-p', 'horizon:=8',
                  '-p', 'hold_timeout_s:=600.0',           # 'no pose yet' holds however slow the start
                  '-p', 'diagnostics_period_s:=0.2')

    def send(p):
        msg = PointStamped()
        msg.header.stamp = cv.time_msg(cv.to_ns(now()))
        msg.header.frame_id = 'chordata_base'
        msg.point.x, msg.point.y, msg.point.z = p
        tip_pub.publish(msg)

    assert dkmpc_testing.spin_until(ros_node, lambda: len(rec.status) > 0, 60), proc.output()
    assert rec.status[-1].qp_status.startswith('hold: no pose yet')
    assert dkmpc_testing.wait_for_subscribers(ros_node, tip_pub, timeout=30), proc.output()

    def stream(seconds, point):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            send(point)
            dkmpc_testing.spin_for(ros_node, 0.05)

    stream(2.0, (0.0, 0.0, 0.42))
    solved = [s for s in rec.status if s.qp_status == 'solved']
    assert solved, ([s.qp_status for s in rec.status][-5:], len(rec.status), len(rec.cmds), proc.output())
    assert all(s.pose_fresh and s.reference_fresh for s in solved)
    assert all(s.controller.endswith(model.model_id) for s in solved)
    assert all(np.all((c >= 0) & (c <= 40)) and c.shape == (9,) for c in rec.cmds)
    # the step's timing on /diagnostics: each stage over the window, the ticks and the missed deadlines
    timing = [cv.diagnostic_status(d, 'mpc: step timing') for d in diags]
    timing = [t for t in timing if t is not None and any(kv.key == 'step_us' for kv in t.values)]
    assert timing, [st.name for d in diags for st in d.status]
    keys = {kv.key for kv in timing[-1].values}
    assert {'encode_us', 'estimate_us', 'target_us', 'qp_us', 'solve_us', 'step_us', 'publish_us',
            'period_jitter_us', 'ticks', 'missed_deadlines'} <= keys, keys

    for _ in range(3):                                   # NaN poses: ignored and counted
        send((math.nan, 0.0, 0.42))
        dkmpc_testing.spin_for(ros_node, 0.02)
    stream(0.5, (0.0, 0.0, 0.42))
    assert any('nan_poses=3' in s.qp_status for s in rec.status[-5:]), ([s.qp_status for s in rec.status[-5:]], len(rec.status), proc.output())

    n0 = len(rec.status)                                 # poses stop: vent after the timeout
    assert dkmpc_testing.spin_until(
        ros_node, lambda: any(s.qp_status.startswith("vent: no pose for") for s in rec.status[n0:]), 10), \
        ([s.qp_status for s in rec.status[n0:]][-3:], proc.output()[-3000:])
    assert dkmpc_testing.spin_until(ros_node, lambda: np.all(rec.cmds[-1] == 0.0), 5)
    assert not rec.status[-1].pose_fresh

    n1 = len(rec.status)                                 # poses return: planning resumes
    stream(1.0, (0.0, 0.0, 0.42))
    assert any(s.qp_status.startswith('solved') for s in rec.status[n1:])
    proc.stop()
    out = proc.output()
    assert 'the encoder serves model' in out and 'deep-000000000000' in out, out


@pytest.mark.graph
def test_reference_node_publishes_a_latched_stamped_path(ros_node, launch):
    from nav_msgs.msg import Path

    from dkmpc_common.conversions import path_to_arrays
    from dkmpc_controller.reference_track import ReferenceTrack
    path_to_track = lambda msg: ReferenceTrack(*path_to_arrays(msg))
    t_start = ros_node.get_clock().now().nanoseconds * 1e-9
    proc = launch('dkmpc_controller', 'reference', '--ros-args', '-p', 'trajectory:=T',
                  '-p', 'duration_s:=10.0', '-p', 'start_delay_s:=3.0', '-p', 'size:=0.03')
    got = []
    # subscribe late: transient-local must still deliver the path
    assert dkmpc_testing.spin_until(ros_node, lambda: ros_node.count_publishers(topics.resolved(topics.REFERENCE)) > 0, 60), \
        proc.output()
    ros_node.create_subscription(Path, topics.resolved(topics.REFERENCE), got.append, LATCHED)
    assert dkmpc_testing.spin_until(ros_node, lambda: got, 30), proc.output()
    track = path_to_track(got[0])
    assert len(got[0].poses) == 201
    assert got[0].header.frame_id == 'chordata_base'
    assert track.end - track.start == pytest.approx(10.0, abs=1e-6)
    assert t_start + 3.0 - 0.5 < track.start < time.time() + 3.0 + 0.5
    assert np.ptp(track.xyz[:, 0]) == pytest.approx(0.03, rel=1e-6)


@pytest.mark.graph
def test_reference_node_repeats_laps_back_to_back(ros_node, launch):
    from nav_msgs.msg import Path

    from dkmpc_common.conversions import path_to_arrays
    from dkmpc_controller.reference_track import ReferenceTrack
    path_to_track = lambda msg: ReferenceTrack(*path_to_arrays(msg))
    got = []
    ros_node.create_subscription(Path, topics.resolved(topics.REFERENCE), got.append, LATCHED)
    proc = launch('dkmpc_controller', 'reference', '--ros-args', '-p', 'trajectory:=O', '-p', 'duration_s:=1.0',
                  '-p', 'start_delay_s:=0.5', '-p', 'repeat:=true')
    assert dkmpc_testing.spin_until(ros_node, lambda: len(got) >= 3, 60), proc.output()
    a, b = path_to_track(got[0]), path_to_track(got[1])
    assert b.start == pytest.approx(a.end + 0.05, abs=1e-6)     # the next lap starts one dt after
    np.testing.assert_allclose(a.xyz, b.xyz)


@pytest.mark.graph
def test_reference_node_refuses_a_csv_in_millimetres(launch, tmp_path):
    csv = tmp_path / 'line.csv'
    csv.write_text('t,x,y,z\n0,0.0,0.0,448.5\n10,20.0,0.0,449.3\n')           # mm read as m
    proc = launch('dkmpc_controller', 'reference', '--ros-args', '-p', f'trajectory:={csv}')
    assert proc.wait(timeout=30) == 2
    out = dkmpc_testing.without_dds_log(proc.output())
    assert 'point 0 at [0, 0, 448.5] m is outside the plausible volume' in out and 'millimetres' in out, out
    assert len(out.strip().splitlines()) == 1, out


@pytest.mark.graph
def test_reference_node_warns_when_the_path_leaves_the_training_range(ros_node, launch):
    from std_msgs.msg import String
    info = ros_node.create_publisher(String, topics.resolved(topics.MODEL_INFO), LATCHED)
    info.publish(String(data='{"model_id": "deep-0123456789ab", "loaded": true, '
                             '"tip_range_m": {"lo": [-0.01, -0.01, 0.40], "hi": [0.01, 0.01, 0.46]}}'))
    proc = launch('dkmpc_controller', 'reference', '--ros-args', '-p', 'trajectory:=O')      # 40 mm letter
    assert dkmpc_testing.spin_until(ros_node, lambda: "training range" in proc.output(), 30), proc.output()
    out = proc.output()
    assert "leaves model deep-0123456789ab's training range of the tip by up to x 10.0 mm, y 10.0 mm" in out, out


@pytest.mark.graph
def test_mpc_node_over_its_time_limit_falls_back_and_says_so(ros_node, launch, tmp_path):
    """Every solve late (time_limit_s 1 ns): the status says fallback and why, the command stays the
    shifted plan, here the initial input u_init_kpa, never an unfinished solve's output."""
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Path

    from dkmpc_common import conversions as cv
    write_rbf_artifact(tmp_path / 'm.npz')
    rec = Recorder(ros_node)
    path_pub = ros_node.create_publisher(Path, topics.resolved(topics.REFERENCE), LATCHED)
    tip_pub = ros_node.create_publisher(PointStamped, topics.resolved(topics.TIP), qos_profile_sensor_data)
    now_ns = lambda: ros_node.get_clock().now().nanoseconds
    path_pub.publish(cv.path([now_ns() * 1e-9], [[0.02, 0.0, 0.42]], now_ns(), 'chordata_base'))
    proc = launch('dkmpc_controller', 'mpc', '--ros-args', '-p', f'model:={tmp_path / "m.npz"}',
                  '-p', 'time_limit_s:=1e-9', '-p', 'u_init_kpa:=5.0', '-p', 'hold_timeout_s:=600.0',
                  '-p', 'encoder_check_timeout_s:=0.0')
    assert dkmpc_testing.wait_for_subscribers(ros_node, tip_pub, timeout=30), proc.output()

    def fallbacks():
        tip_pub.publish(cv.point_stamped([0.0, 0.0, 0.42], now_ns(), 'chordata_base'))
        return sum(s.qp_status.startswith('fallback: ') for s in rec.status) >= 5
    assert dkmpc_testing.spin_until(ros_node, fallbacks, 30, period=0.05), proc.output()
    late = [s.qp_status for s in rec.status if s.qp_status.startswith('fallback: ')]
    assert all(s in ('fallback: daqp exitflag -7 (time limit)',) or s.startswith('fallback: timeout ')
               for s in late), late
    assert not any(s.qp_status.startswith('solved') for s in rec.status)
    assert rec.cmds and all(np.all(c == 5.0) for c in rec.cmds), ([s.qp_status for s in rec.status], rec.cmds[-3:])


@pytest.mark.graph
def test_mpc_with_sim_time_waits_for_the_clock(ros_node, launch, tmp_path):
    """use_sim_time: poses before the first /clock are not aged against time 0 (the status once read
    'hold: no pose for 1797292997.56 s'); nothing is commanded until the clock runs."""
    from geometry_msgs.msg import PointStamped
    from rosgraph_msgs.msg import Clock

    from dkmpc_common import conversions as cv
    write_rbf_artifact(tmp_path / 'm.npz')
    rec = Recorder(ros_node)
    tip_pub = ros_node.create_publisher(PointStamped, topics.resolved(topics.TIP), qos_profile_sensor_data)
    clock_pub = ros_node.create_publisher(Clock, '/clock', 10)
    proc = launch('dkmpc_controller', 'mpc', '--ros-args', '-p', f'model:={tmp_path / "m.npz"}',
                  '-p', 'use_sim_time:=true', '-p', 'encoder_check_timeout_s:=0.0')
    assert dkmpc_testing.wait_for_subscribers(ros_node, tip_pub, timeout=30), proc.output()
    t_ns = 1_797_292_997_000_000_000
    for _ in range(20):                                   # poses, no clock yet
        tip_pub.publish(cv.point_stamped([0.0, 0.0, 0.42], t_ns, 'chordata_base'))
        dkmpc_testing.spin_for(ros_node, 0.05)
    assert rec.status == [] and rec.cmds == []
    assert dkmpc_testing.wait_for_subscribers(ros_node, clock_pub, timeout=30), proc.output()
    for k in range(40):                                   # the clock starts
        clock_pub.publish(cv.clock(t_ns + k * 50_000_000))
        dkmpc_testing.spin_for(ros_node, 0.05)
    assert dkmpc_testing.spin_until(ros_node, lambda: rec.status, 10), proc.output()
    assert all(s.qp_status.startswith('hold: no pose yet') for s in rec.status), [s.qp_status for s in rec.status]


@pytest.mark.graph
def test_reference_node_on_sim_time_stamps_its_laps_from_the_first_clock(ros_node, launch):
    """use_sim_time with repeat: nothing before the first /clock, then lap 0 stamped from that time and one
    path per lap as the clock runs (stamped from time 0, every tick published another lap of the past:
    hundreds a second, which starved the mpc node's timer at real-time factor 10)."""
    from nav_msgs.msg import Path
    from rosgraph_msgs.msg import Clock

    from dkmpc_common import conversions as cv
    from dkmpc_common.conversions import path_to_arrays
    got = []
    ros_node.create_subscription(Path, topics.resolved(topics.REFERENCE), got.append, LATCHED)
    clock_pub = ros_node.create_publisher(Clock, '/clock', 10)
    proc = launch('dkmpc_controller', 'reference', '--ros-args', '-p', 'trajectory:=O', '-p', 'duration_s:=1.0',
                  '-p', 'start_delay_s:=0.5', '-p', 'repeat:=true', '-p', 'use_sim_time:=true')
    assert dkmpc_testing.wait_for_subscribers(ros_node, clock_pub, timeout=30), proc.output()
    dkmpc_testing.spin_for(ros_node, 1.0)
    assert got == [], 'a path before the clock runs'
    t0 = 1_797_292_997_000_000_000
    for k in range(100):                                  # 5 s of sim time (laps of 1.05 s)
        clock_pub.publish(cv.clock(t0 + k * 50_000_000))
        dkmpc_testing.spin_for(ros_node, 0.02)
    dkmpc_testing.spin_for(ros_node, 0.5)
    assert 3 <= len(got) <= 6, (len(got), proc.output())
    starts = [path_to_arrays(m)[0][0] for m in got]
    assert starts[0] >= t0 / 1e9 and starts[0] == pytest.approx(t0 / 1e9 + 0.5, abs=0.2)
    np.testing.assert_allclose(np.diff(starts), 1.05, atol=1e-6)      # back to back, one per lap
