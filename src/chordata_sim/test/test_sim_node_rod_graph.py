"""The `sim` node on plant 'rod' over DDS: the same topics, rate, commands, refusals, /clock, markers."""
import numpy as np
import pytest
from rosgraph_msgs.msg import Clock
from sim_probe import Probe
from visualization_msgs.msg import MarkerArray

import dkmpc_testing
from chordata_sim.simulator import Simulator
from dkmpc_common import conversions as cv
from dkmpc_common import topics

pytestmark = pytest.mark.graph


@pytest.fixture(scope='module')
def rod_core():
    """The rod in-process: compiles its kernels into numba's disk cache first (once per machine),
    so the node's start is not spent compiling."""
    pytest.importorskip('elastica')
    return Simulator(plant='rod')


def test_rod_node_publishes_at_the_tracker_rate_acts_on_commands_and_refuses_bad_ones(
        launch, ros_node, rod_core):
    proc = launch('chordata_sim', 'sim', '--ros-args', '-p', 'plant:=rod', '-p', 'seed:=2',
                  '-p', 'diagnostics_period_s:=0.3', '-p', 'publish_markers:=true')
    markers = []
    ros_node.create_subscription(MarkerArray, topics.resolved(topics.BACKBONE), markers.append, 1)
    probe = Probe(ros_node)
    probe.wait_ready(proc)
    assert np.linalg.norm(cv.point_to_array(probe.tips[-1].point) - [0, 0, 0.45]) < 0.002
    n0, d0 = len(probe.tips), dkmpc_testing.spin_until(ros_node, lambda: probe.diag(), 5.0)
    assert d0 and probe.diag()['plant'] == 'rod'
    p = np.r_[30.0, 0, 0, 0, 0, 30.0, 0, 0, 0]
    probe.send(p)
    probe.spin_until(lambda: len(probe.tips) >= n0 + 100, 30.0)          # 5 s of frames: settled
    stamps = np.array([cv.stamp_s(m) for m in probe.tips[n0:]])
    steps = np.diff(stamps) / 0.05
    assert np.all(np.abs(steps - np.round(steps)) < 1e-3) and np.all(np.round(steps) >= 1)
    assert (stamps[-1] - stamps[0]) / len(stamps) == pytest.approx(0.05, rel=0.1)   # 20 Hz, few drops
    got = np.mean([cv.point_to_array(m.point) for m in probe.tips[-10:]], axis=0)
    expect = rod_core.static_tip(p)
    assert np.linalg.norm(expect - [0, 0, 0.45]) > 0.03                   # the command acts ...
    assert np.linalg.norm(got - expect) < 0.003, (got, expect)            # ... as the rod says
    probe.send([20.0] * 8)                                                # malformed: 8 channels
    assert probe.spin_until(lambda: probe.diag().get('rejected') == '1', 10.0), probe.diag()
    assert probe.spin_until(lambda: 'rejected' in probe.states[-1].status, 5.0)
    assert list(probe.states[-1].setpoints_kpa) == list(p)                # the last good one stays
    n = len(probe.tips)
    assert probe.spin_until(lambda: len(probe.tips) >= n + 10, 10.0), 'the node stopped publishing'
    assert markers and len(markers[-1].markers[0].points) == 25
    assert proc.alive()


def test_rod_node_faster_than_real_time_publishes_clock(launch, ros_node, rod_core):
    proc = launch('chordata_sim', 'sim', '--ros-args', '-p', 'plant:=rod', '-p', 'real_time_factor:=3.0')
    clocks = []
    ros_node.create_subscription(Clock, '/clock', clocks.append, 10)
    Probe(ros_node).wait_ready(proc)
    assert dkmpc_testing.spin_until(ros_node, lambda: clocks, 15.0), proc.output()
    c0 = cv.time_to_ns(clocks[-1].clock)
    assert dkmpc_testing.spin_until(ros_node, lambda: cv.time_to_ns(clocks[-1].clock) > c0 + 3_000_000_000, 20)
