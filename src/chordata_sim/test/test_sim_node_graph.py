"""The `sim` node over DDS: commands in, tip/state/diagnostics out, bad input rejected."""
import math
import os

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory
from rosgraph_msgs.msg import Clock
from sim_probe import Probe
from visualization_msgs.msg import MarkerArray

import dkmpc_testing
from chordata_sim.config import SimConfig
from chordata_sim.simulator import Simulator
from dkmpc_common import conversions as cv
from dkmpc_common import topics

pytestmark = pytest.mark.graph
PARAMS = os.path.join(get_package_share_directory('chordata_sim'), 'config', 'sim.yaml')


def test_tip_moves_as_the_core_predicts(launch, ros_node):
    proc = launch('chordata_sim', 'sim', '--ros-args', '--params-file', PARAMS,
                  '-p', 'seed:=3', '-p', 'arm.payload_kg:=0.1')
    probe = Probe(ros_node)
    probe.wait_ready(proc)
    rest = cv.point_to_array(probe.tips[-1].point)
    assert probe.tips[-1].header.frame_id == 'chordata_base'
    assert np.linalg.norm(rest - [0, 0, 0.45]) < 0.002
    stamps = np.array([cv.stamp_s(m) for m in probe.tips])
    assert np.all(np.diff(stamps) > 0)
    assert np.all(np.abs(np.diff(stamps) / 0.05 - np.round(np.diff(stamps) / 0.05)) < 1e-3)
    p = np.r_[30.0, 0, 0, 0, 0, 30.0, 0, 0, 0]
    probe.send(p)
    n0 = len(probe.tips)
    probe.spin_until(lambda: len(probe.tips) >= n0 + 100, 30.0)   # 5 s of frames: settled
    got = np.mean([cv.point_to_array(m.point) for m in probe.tips[-10:]], axis=0)
    cfg = SimConfig()
    cfg.arm.payload_kg = 0.1
    expect = Simulator(cfg).static_tip(p)
    assert np.linalg.norm(expect - rest) > 0.03                    # the tip really moves ...
    assert np.linalg.norm(got - expect) < 0.003, (got, expect)    # ... where the core says
    assert probe.spin_until(lambda: probe.states and probe.states[-1].setpoints_kpa[5] == 30.0, 5.0)
    st = probe.states[-1]
    assert not st.vented and st.status == 'ok'
    assert np.allclose(st.pressures_kpa, p, atol=0.5)


def test_bad_commands_rejected_counted_and_node_keeps_publishing(launch, ros_node):
    proc = launch('chordata_sim', 'sim', '--ros-args', '-p', 'diagnostics_period_s:=0.2')
    probe = Probe(ros_node)
    probe.wait_ready(proc)
    probe.send([20.0] * 9)
    assert probe.spin_until(lambda: probe.states and list(probe.states[-1].setpoints_kpa) == [20.0] * 9, 10.0)
    probe.send([20.0] * 8)
    probe.send([1.0] * 8 + [math.nan])
    probe.send([math.inf] + [1.0] * 8)
    assert probe.spin_until(lambda: probe.diag().get('rejected') == '3', 15.0), probe.diag()
    d = probe.diag()
    assert d['commands'] == '1' and d['clamped'] == '0'
    assert 'non-finite' in d['last_rejected']
    assert probe.diags[-1].status[0].level == bytes([1])            # WARN
    assert probe.spin_until(lambda: 'rejected' in probe.states[-1].status, 5.0)
    assert list(probe.states[-1].setpoints_kpa) == [20.0] * 9       # the last good command stays
    n = len(probe.tips)
    assert probe.spin_until(lambda: len(probe.tips) >= n + 20, 15.0), 'the node stopped publishing'
    probe.send([50.0] * 4 + [-3.0] + [10.0] * 4)
    assert probe.spin_until(lambda: probe.diag().get('clamped') == '1', 15.0), probe.diag()
    assert probe.diag()['clamped_channels'] == '5'
    assert probe.spin_until(lambda: list(probe.states[-1].setpoints_kpa) == [40.0] * 4 + [0.0] + [10.0] * 4, 5.0)
    assert proc.alive()


def test_faster_than_real_time_publishes_clock_and_markers(launch, ros_node):
    proc = launch('chordata_sim', 'sim', '--ros-args', '-p', 'real_time_factor:=4.0',
                  '-p', 'publish_markers:=true')
    clocks, markers = [], []
    ros_node.create_subscription(Clock, '/clock', clocks.append, 10)
    ros_node.create_subscription(MarkerArray, topics.resolved(topics.BACKBONE), markers.append, 1)
    probe = Probe(ros_node)
    probe.wait_ready(proc)
    assert dkmpc_testing.spin_until(ros_node, lambda: clocks, 15.0), proc.output()   # /clock discovered too
    # simulated time runs on /clock (its speed is a benchmark figure: ./dkmpc bench sim_node)
    c0 = cv.time_to_ns(clocks[-1].clock)
    assert dkmpc_testing.spin_until(ros_node, lambda: cv.time_to_ns(clocks[-1].clock) > c0 + 2_000_000_000, 30)
    t = np.array([cv.time_to_ns(c.clock) for c in clocks])
    # /clock moves by whole tracker periods (50 ms), on the tracker samples' grid, mostly one per message:
    # the mpc on sim time ticks once per message (the control rate held at any real-time factor)
    steps = np.diff(t)
    assert np.all(steps > 0) and np.all((t - cv.stamp_ns(probe.tips[0])) % 50_000_000 == 0), np.unique(steps)
    assert np.mean(steps == 50_000_000) > 0.5, np.unique(steps, return_counts=True)
    assert markers, proc.output()
    line = markers[-1].markers[0]
    assert len(line.points) == 25 and line.header.frame_id == 'chordata_base'
    assert line.points[-1].z == pytest.approx(0.45, abs=1e-6)


@pytest.mark.parametrize('arg, words', [('tracker.dropout_rate:=2.0', 'tracker.dropout_rate'),
                                        ('arm.segment_lengths_m:=[0.1,0.2]', 'needs 3 values')])
def test_bad_parameters_exit_with_a_clear_message(launch, arg, words):
    proc = launch('chordata_sim', 'sim', '--ros-args', '-p', arg)
    assert proc.wait(timeout=30) == 2
    out = proc.output()
    assert words in out and 'Traceback' not in out, out
