"""Calibration (camera -> chordata_base) and the bring-up check on the in-process simulator: the
simulator's tip seen through a known rotated and translated camera; tubes swapped and a channel
dead by wrapping its command mapping.  The simulator is used here only (the driver never imports it)."""
import math

import numpy as np
import pytest

from chordata_driver import bringup_check as bc
from chordata_driver import calibration as cal
from chordata_driver.arm_protocol import Recording, SimArm, Step, run_plan
from chordata_driver.tracker_core import RigidTransform, quat_to_matrix
from dkmpc_common import topics

sim_mod = pytest.importorskip('chordata_sim.simulator')

Q_CAM = np.array([0.3, -0.2, 0.9, 0.25]) / np.linalg.norm([0.3, -0.2, 0.9, 0.25])   # camera in chordata_base
T_CAM = np.array([0.12, -0.05, 0.70])                                                # m
R_CAM = quat_to_matrix(Q_CAM)


def to_camera(p_base):
    """p_base = R p_camera + t  ->  p_camera."""
    return R_CAM.T @ (np.asarray(p_base) - T_CAM)


def rotation_error_deg(q):
    R = cal.matrix_from_quat(q)
    return math.degrees(math.acos(np.clip((np.trace(R.T @ R_CAM) - 1) / 2, -1, 1)))


def calibration_recording(seed=0, channel_map=None):
    sim = sim_mod.Simulator(seed=seed)
    return run_plan(SimArm(sim, to_frame=to_camera, channel_map=channel_map), cal.plan()), sim


@pytest.mark.parametrize('seed', [0, 3])
def test_calibration_on_the_simulator_is_within_1_mm_and_1_deg(seed):
    rec, sim = calibration_recording(seed)
    res = cal.estimate(cal.moves_from_recording(rec))
    assert rotation_error_deg(res.rotation_xyzw) < 1.0
    assert np.linalg.norm(res.translation_m - T_CAM) < 1e-3
    # what the tracker then publishes: the rest tip at (0, 0, 0.45), channel 0 towards -x
    tr = RigidTransform(res.translation_m, res.rotation_xyzw)
    assert tr.apply(res.rest_tip_camera_m) == pytest.approx([0.0, 0.0, 0.45], abs=1e-3)
    assert all(abs(r) < 1.0 for r in res.azimuth_residual_deg.values()), res.azimuth_residual_deg
    assert res.notes == []
    # the commands stayed bounded and the arm was vented at the end
    cmds = np.array([c for _, c in rec.commands])
    assert cmds.max() <= 15.0 + 1e-9 and np.all((cmds > 0).sum(axis=1) <= 1)
    assert np.all(rec.commands[-1][1] == 0) and np.all(sim.setpoints_kpa() == 0)


def test_calibration_needs_a_segment_and_refuses_a_mirrored_one():
    rec, _ = calibration_recording(1)
    moves = cal.moves_from_recording(rec)
    with pytest.raises(ValueError, match='three channels of one segment'):
        cal.estimate(moves[:2])

    def swap_1_2(p):
        q = np.array(p, float)
        q[1], q[2] = p[2], p[1]
        return q
    rec, _ = calibration_recording(1, swap_1_2)
    with pytest.raises(ValueError, match='mirrored'):
        cal.estimate(cal.moves_from_recording(rec))


@pytest.mark.slow
def test_calibration_from_a_bag_and_the_calibrate_cli(tmp_path, launch):
    """The same recording written as a rosbag2 bag (as `ros2 bag record` would) and read back by
    `ros2 run chordata_driver calibrate -p bag:=...`: the params file it writes is the tracker's."""
    from dkmpc_common import conversions as cv
    from dkmpc_common.params_files import read_params_file
    from dkmpc_model.data.bag_io import BagWriter, typestore
    rec, _ = calibration_recording(2)
    t0 = 1.7e9
    ts = typestore()
    bag = tmp_path / 'calib_bag'
    with BagWriter(bag, ts=ts) as w:
        for t, p in rec.commands:
            w.write(topics.resolved(topics.PRESSURE_CMD), 'dkmpc_msgs/msg/PressureCommand',
                    cv.pressure_command(p.tolist(), cv.to_ns(t0 + t), types=ts.types), cv.to_ns(t0 + t))
        for t, xyz in rec.tips:
            w.write(topics.resolved(topics.TIP), 'geometry_msgs/msg/PointStamped',
                    cv.point_stamped(xyz, cv.to_ns(t0 + t), 'camera', types=ts.types), cv.to_ns(t0 + t + 0.05))
    out = tmp_path / 'cal.yaml'
    proc = launch('chordata_driver', 'calibrate', '--ros-args', '-p', f'bag:={bag}', '-p', f'output:={out}')
    assert proc.wait(timeout=60) == 0, proc.output()
    values = read_params_file(out, 'tracker')
    expected = cal.estimate(cal.moves_from_recording(rec))
    assert values['calibration.translation_m'] == pytest.approx(expected.translation_m, abs=1e-6)
    assert values['calibration.rotation_xyzw'] == pytest.approx(expected.rotation_xyzw, abs=1e-6)
    assert rotation_error_deg(values['calibration.rotation_xyzw']) < 1.0
    # a bag of tips already in chordata_base (the wrong frame) has nothing to calibrate on
    proc = launch('chordata_driver', 'calibrate', '--ros-args', '-p', f'bag:={bag}', '-p', f'output:={out}x',
                  '-p', 'camera_frame_id:=chordata_base')
    assert proc.wait(timeout=60) == 1, proc.output()
    assert 'no single-channel move was recorded' in proc.output()


def test_plans_are_bounded_and_vent_even_when_the_arm_fails():
    class Failing(SimArm):
        def wait(self, d):
            super().wait(d)
            if self.sim.t > 1.5:
                raise RuntimeError('tracker lost')
    sim = sim_mod.Simulator(seed=0)
    arm = Failing(sim)
    with pytest.raises(RuntimeError, match='tracker lost'):
        run_plan(arm, [Step(0, 15.0, 3.0, 1.0)])
    assert np.all(arm.recording.commands[-1][1] == 0)
    with pytest.raises(ValueError, match=r'kpa in \(0, 25\]'):
        run_plan(SimArm(sim), [Step(0, 30.0, 1.0)])
    with pytest.raises(ValueError, match='channel must be 0..8'):
        run_plan(SimArm(sim), [Step(9, 10.0, 1.0)])


def wired_wrong(p):
    """Tubes of channels 1 and 2 swapped, channel 5 dead."""
    q = np.array(p, dtype=float)
    q[1], q[2] = p[2], p[1]
    q[5] = 0.0
    return q


def test_check_flags_swapped_tubes_and_a_dead_channel():
    sim = sim_mod.Simulator(seed=1)
    rec = run_plan(SimArm(sim, channel_map=wired_wrong), bc.plan(), max_kpa=20.0)
    results = {r.channel: r for r in bc.analyse(rec)}
    assert sorted(results) == list(range(9))
    assert results[1].flags == ['swapped with 2'] and results[2].flags == ['swapped with 1']
    assert results[5].flags == ['dead'] and not results[5].moved and results[5].distance_mm < 0.5
    for c in (0, 3, 4, 6, 7, 8):
        r = results[c]
        assert r.ok, (c, r)
        assert abs(bc.wrap_deg(r.azimuth_deg - r.expected_deg)) < 5.0
        assert 20.0 <= r.delay_ms <= 400.0                  # dead time + lag + one frame, not zero
    assert results[0].distance_mm > results[3].distance_mm > results[6].distance_mm > 1.0
    text = bc.report(list(results.values()))
    assert '3 channel(s) flagged: 1: swapped with 2; 2: swapped with 1; 5: dead' in text
    assert np.all(sim.setpoints_kpa() == 0)


def test_check_on_a_well_wired_arm_flags_nothing():
    sim = sim_mod.Simulator(seed=2)
    results = bc.analyse(run_plan(SimArm(sim), bc.plan(), max_kpa=20.0))
    assert len(results) == 9 and all(r.ok for r in results), bc.report(results)


def test_check_sees_a_tube_moved_to_another_bellows():
    """Channel 0's valve drives bellows 1 of the base segment (and bellows 0 gets nothing)."""
    def moved(p):
        q = np.array(p, dtype=float)
        q[1], q[0] = p[0], 0.0
        return q
    results = {r.channel: r for r in bc.analyse(run_plan(SimArm(sim_mod.Simulator(seed=0), channel_map=moved),
                                                         bc.plan([0, 2]), max_kpa=20.0))}
    assert results[0].flags == ['moves like 1']
    assert Recording().tip_arrays()[1].shape == (0, 3)


@pytest.mark.graph
def test_the_check_node_refuses_without_valves_then_pulses_the_simulated_arm_and_vents(launch, ros_node):
    """The tools' shared node (ros_arm.ArmToolNode) over DDS: with nothing subscribed to the commands it
    does not start (exit 1, the reason); with the simulator as the arm it pulses each channel in turn,
    reports them unflagged and vents at the end (its last commands 0 kPa)."""
    import dkmpc_testing
    from dkmpc_msgs.msg import PressureCommand
    args = ['--ros-args', '-p', 'channels:=[0, 4]', '-p', 'rest_s:=1.0', '-p', 'pulse_s:=1.0', '-p', 'average_s:=0.3']
    proc = launch('chordata_driver', 'check', *args, '-p', 'wait_s:=1.0')
    assert proc.wait(timeout=60) == 1, proc.output()
    assert 'not starting: nothing subscribes to the pressure commands' in proc.output()
    commands = []
    ros_node.create_subscription(PressureCommand, topics.resolved(topics.PRESSURE_CMD),
                                 lambda m: commands.append(list(m.pressures_kpa)), 100)
    launch('chordata_sim', 'sim')
    proc = launch('chordata_driver', 'check', *args)
    dkmpc_testing.spin_until(ros_node, lambda: not proc.alive(), 90)
    assert proc.wait(timeout=5) == 0, proc.output()
    assert 'pulsing channels [0, 4] one at a time at 10 kPa' in proc.output()
    assert 'flagged' not in proc.output(), proc.output()
    peak = np.max(commands, axis=0)
    assert peak[0] == peak[4] == 10.0 and np.count_nonzero(peak) == 2
    assert commands[-1] == [0.0] * 9
