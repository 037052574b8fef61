"""The node's per-tick rules without ROS: timeouts, hold/vent, NaN poses, references by time."""
import numpy as np
import pytest

from dkmpc_common import topics
from dkmpc_controller.control_loop import ControlLoop
from dkmpc_controller.mpc import KoopmanMPC, MPCConfig
from dkmpc_controller.reference_track import ReferenceTrack
from dkmpc_controller.testing.fake_model import MECHANICS, FakeKoopmanModel


def make_loop(**kw):
    m = FakeKoopmanModel(seed=0)
    return ControlLoop(KoopmanMPC(m, MPCConfig(horizon=5, u_init_kpa=3.0, **MECHANICS)), dt=0.05, **kw), m


def test_no_pose_yet_holds_the_initial_command():
    loop, _ = make_loop()
    u, rep = loop.tick(0.0)
    np.testing.assert_allclose(u, 3.0)
    assert rep.status.text() == 'hold: no pose yet' and not rep.pose_fresh


def test_no_reference_holds_then_plans():
    loop, m = make_loop()
    x = m.denormalize_x(np.zeros(3))
    loop.on_pose(0.0, x, 0.0)
    u, rep = loop.tick(0.01)
    assert rep.status.text() == 'hold: no reference' and rep.pose_fresh and not rep.reference_fresh
    loop.on_reference(ReferenceTrack([0.0, 10.0], [x, x + [0.02, 0, 0]]))
    u, rep = loop.tick(0.02)
    assert rep.status.text() == 'solved' and rep.reference_fresh
    assert np.all((u >= 0) & (u <= 40))


@pytest.mark.parametrize('mode', ['hold', 'vent'])
def test_pose_timeout_holds_or_vents_and_resumes(mode):
    loop, m = make_loop(pose_timeout_s=0.3, on_pose_timeout=mode)
    x = m.denormalize_x(np.zeros(3))
    loop.on_reference(ReferenceTrack([0.0], [x + [0.01, 0, 0]]))
    loop.on_pose(0.0, x, 0.0)
    u_plan, rep = loop.tick(0.1)
    assert rep.status.text() == 'solved'
    u, rep = loop.tick(0.5)
    assert rep.status.text().startswith(f'{mode}: no pose for 0.50 s') and not rep.pose_fresh
    np.testing.assert_allclose(u, np.zeros(9) if mode == 'vent' else u_plan)
    loop.on_pose(0.55, x, 0.55)
    _, rep = loop.tick(0.6)
    assert rep.status.text() == 'solved'


def test_nan_poses_are_ignored_and_counted():
    loop, m = make_loop()
    x = m.denormalize_x(np.zeros(3))
    loop.on_reference(ReferenceTrack([0.0], [x]))
    assert loop.on_pose(0.0, x, 0.0)
    assert not loop.on_pose(0.05, [np.nan, 0, 0], 0.05)
    assert not loop.on_pose(float('nan'), x, 0.06)
    assert loop.pose[0] == 0.0 and loop.nan_poses == 2
    _, rep = loop.tick(0.07)
    assert rep.status.text() == 'solved; nan_poses=2'


def test_horizon_references_are_sampled_by_time_with_lead():
    loop, m = make_loop(reference_lead_s=0.1)
    seen = {}
    orig = loop.mpc.step

    def spy(x, refs, ref_now=None, **kw):
        seen['refs'], seen['now'] = refs, ref_now
        return orig(x, refs, ref_now=ref_now, **kw)
    loop.mpc.step = spy
    x0 = m.denormalize_x(np.zeros(3))
    loop.on_reference(ReferenceTrack([10.0, 11.0], [x0, x0 + [0.1, 0, 0]]))
    loop.on_pose(10.2, x0, 10.3)
    loop.tick(10.3)
    np.testing.assert_allclose(seen['refs'][:, 0] - x0[0], 0.1 * (0.4 + 0.05 * np.arange(1, 6)))
    np.testing.assert_allclose(seen['now'][0] - x0[0], 0.02)   # the reference at the pose's stamp


def test_unreachable_reference_is_reported():
    loop, m = make_loop()
    loop.on_pose(0.0, m.denormalize_x(np.zeros(3)), 0.0)
    loop.on_reference(ReferenceTrack([0.0], [[3.0, 3.0, 3.0]]))
    u, rep = loop.tick(0.01)
    assert 'reference unreachable' in rep.status.text()
    assert np.all((u >= 0) & (u <= 40))
    with pytest.raises(ValueError, match='on_pose_timeout'):
        make_loop(on_pose_timeout='explode')


def test_hold_before_any_plan_is_within_the_bounds_exactly():
    m = FakeKoopmanModel(seed=0, u_lo=0.013, u_hi=39.97)      # data ranges that are not exactly 0-40
    loop = ControlLoop(KoopmanMPC(m, MPCConfig(horizon=3, u_init_kpa=0.0)), dt=0.05)
    u, _ = loop.tick(0.0)
    assert np.all(u >= 0.0) and np.all(u <= 40.0), u


def test_a_pose_in_millimetres_is_implausible_holds_then_vents():
    loop, m = make_loop(hold_timeout_s=1.0)
    loop.on_reference(ReferenceTrack([0.0], [m.denormalize_x(np.zeros(3))]))
    assert not loop.on_pose(0.0, [0.0, 0.0, 450.0], 0.0)         # 't 0 0 450': mm read as m
    u, rep = loop.tick(0.05)
    assert rep.status.word == 'hold' and not rep.pose_fresh
    assert rep.status.detail.startswith('pose implausible: [0, 0, 450] m is more than pose_limit_m = 2 m')
    assert 'implausible_poses=1' in rep.status.notes
    np.testing.assert_allclose(u, 3.0)                             # the initial command, not 40 kPa
    u, rep = loop.tick(1.1)
    assert rep.status.word == 'vent' and 'hold_timeout_s' in rep.status.detail
    np.testing.assert_allclose(u, 0.0)


def test_a_pose_outside_the_training_range_plus_margin_is_implausible():
    loop, m = make_loop()
    hi = m.denormalize_x(np.ones(3))                               # x, y <= 0.1, z <= 0.45 m
    assert loop.on_pose(0.0, hi + [0.09, 0, 0], 0.0)               # inside the 0.1 m margin
    assert not loop.on_pose(0.05, hi + [0.0, 0.0, 0.11], 0.05)
    assert 'outside the training range' in loop.last_implausible and loop.pose[0] == 0.0


def test_a_lost_pose_holds_at_most_hold_timeout_then_vents_and_resumes():
    loop, m = make_loop(pose_timeout_s=0.5, hold_timeout_s=2.0)
    x = m.denormalize_x(np.zeros(3))
    loop.on_reference(ReferenceTrack([0.0], [x + [0.01, 0, 0]]))
    loop.on_pose(0.0, x, 0.0)
    u_plan, _ = loop.tick(0.05)
    u, rep = loop.tick(2.4)                                        # lost 1.9 s ago: hold
    assert rep.status.text() == 'hold: no pose for 2.40 s'
    np.testing.assert_allclose(u, u_plan)
    u, rep = loop.tick(2.6)                                        # lost 2.1 s ago: vent
    assert rep.status.text() == 'vent: no pose for 2.60 s (held 2 s, hold_timeout_s)'
    np.testing.assert_allclose(u, 0.0)
    loop.on_pose(2.65, x, 2.65)
    _, rep = loop.tick(2.7)
    assert rep.status.text() == 'solved'


def test_no_pose_ever_vents_after_hold_timeout():
    loop, _ = make_loop(hold_timeout_s=2.0)
    assert loop.tick(10.0)[1].status.text() == 'hold: no pose yet'
    u, rep = loop.tick(12.1)
    assert rep.status.word == 'vent'
    np.testing.assert_allclose(u, 0.0)


def test_a_channel_count_mismatch_sends_nothing():
    loop, m = make_loop()
    x = m.denormalize_x(np.zeros(3))
    loop.on_reference(ReferenceTrack([0.0], [x]))
    loop.on_pose(0.0, x, 0.0)
    loop.on_channels(18, topics.resolved(topics.PRESSURE_STATE))
    u, rep = loop.tick(0.05)
    assert u is None and rep.status.word == 'refused'
    assert rep.status.detail == ('the model has 9 inputs but /chordata/pressure_state report 18 channels: '
                                    'wrong model or command topic at training?')
    loop.on_channels(9)
    assert loop.tick(0.1)[1].status.text() == 'solved'


def test_a_pose_delivered_late_is_predicted_over_the_periods_between_the_stamps_not_the_ticks():
    """A starved tracker (or simulator faster than real time) delivers a pose after ticks without one:
    the estimator predicts from the previous pose over the periods between their stamps, while the
    inputs sent since the new pose's stamp are the latency.  A dropped frame is two periods."""
    loop, m = make_loop(delay_source='stamps')
    calls = []
    step = loop.mpc.step

    def spy(*a, **kw):
        calls.append((kw['delay'], kw['fresh'], kw['since_previous']))
        return step(*a, **kw)
    loop.mpc.step = spy
    x = m.denormalize_x(np.zeros(3))
    loop.on_reference(ReferenceTrack([0.0], [x]))
    t = [0.05 * k for k in range(12)]
    loop.on_pose(t[0], x, t[1])
    loop.tick(t[1])                          # the first pose: nothing before it, nothing sent yet
    loop.on_pose(t[1], x, t[2])
    loop.tick(t[2])                          # the usual: one period, the command at t[1] is the latency
    loop.tick(t[3])
    loop.tick(t[4])                          # no new pose: planned on again
    loop.on_pose(t[2], x, t[5])
    loop.tick(t[5])                          # late: one period after the previous, 3 commands since
    loop.tick(t[6])
    loop.on_pose(t[5], x, t[7])
    loop.tick(t[7])                          # the poses of t[3], t[4] dropped: three periods
    assert calls == [(0, True, None), (1, True, 1), (2, False, None), (3, False, None), (3, True, 1),
                     (4, False, None), (2, True, 3)]
