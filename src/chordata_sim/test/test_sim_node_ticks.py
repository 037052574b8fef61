"""The sim node's tick period (at most 10 ms; above real time a whole fraction of a tracker period),
the simulated time each tick publishes on /clock, and its writers' history."""
import math

import numpy as np
import pytest

from chordata_sim.sim_node import CLOCK_BURST, MAX_TICK_S, MIN_TICK_S, clock_steps_ns, stream_qos, tick_period_s


@pytest.mark.parametrize('rtf', [1.5, 2.0, 3.0, 4.0, 7.3, 10.0, 20.0, 99.0])
def test_above_real_time_the_ticks_divide_a_tracker_period(rtf):
    tick = tick_period_s(0.05, rtf)
    per_period = 0.05 / rtf / tick
    assert tick <= MAX_TICK_S + 1e-12
    assert per_period == pytest.approx(round(per_period), abs=1e-9) and round(per_period) >= 1
    # the fewest ticks that keep within MAX_TICK_S: no busier than it must be
    assert round(per_period) == math.ceil(0.05 / rtf / MAX_TICK_S - 1e-9)


def test_at_real_time_and_beyond_the_ceiling_the_bounds_hold():
    assert tick_period_s(0.05, 1.0) == MAX_TICK_S and tick_period_s(0.05, 0.5) == MAX_TICK_S
    assert tick_period_s(0.05, 200.0) == MIN_TICK_S


P = 50_000_000


def test_the_clock_steps_each_tracker_period_once_on_the_periods_grid():
    assert clock_steps_ns(-1, 123_000_000, P) == [100_000_000]              # the first: the period begun
    assert clock_steps_ns(100_000_000, 149_999_999, P) == []                # not a new period yet
    assert clock_steps_ns(100_000_000, 150_000_000, P) == [150_000_000]
    # a late tick finds the simulation two periods on: both, in order
    assert clock_steps_ns(100_000_000, 205_000_000, P) == [150_000_000, 200_000_000]


def test_a_clock_far_behind_the_simulation_publishes_the_latest_periods():
    steps = clock_steps_ns(0, 100 * P + 3, P)
    assert len(steps) == CLOCK_BURST and steps[-1] == 100 * P and np.all(np.diff(steps) == P)


def test_the_tip_and_state_writers_keep_a_wall_second_at_any_real_time_factor():
    """A reliable reader (the recorder) gets a lost sample repaired while it is in the writer's history:
    1 s of wall time, 20 samples at real time, 200 at factor 10 (the tracker's 20 Hz, 10x faster)."""
    assert stream_qos(20.0, 1.0).depth == 20 and stream_qos(20.0, 0.5).depth == 20
    assert stream_qos(20.0, 10.0).depth == 200 and stream_qos(50.0, 4.0).depth == 200
    assert stream_qos(20.0, 10.0).reliability == stream_qos(20.0, 1.0).reliability


@pytest.mark.parametrize('rtf, depth', [(1.0, 20), (10.0, 200)])
def test_the_sim_node_writes_tips_and_states_with_that_history(ros_node, rtf, depth):
    from chordata_sim.sim_node import SimNode
    from dkmpc_testing import node_params
    node = SimNode(context=ros_node.context, parameter_overrides=node_params(real_time_factor=rtf))
    try:
        assert node.pub_tip.qos_profile.depth == depth and node.pub_state.qos_profile.depth == depth
    finally:
        node.destroy_node()
