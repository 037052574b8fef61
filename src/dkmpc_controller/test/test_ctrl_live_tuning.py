"""Run-time changes of the controller without ROS: built off the step (KoopmanMPC.retune), swapped in
at a tick boundary (ControlLoop.stage), the running state carried over, what may not change refused."""
from dataclasses import replace

import numpy as np
import pytest

from dkmpc_controller.control_loop import ControlLoop
from dkmpc_controller.mpc import LIVE, KoopmanMPC, MPCConfig
from dkmpc_controller.reference_track import ReferenceTrack
from dkmpc_controller.settings import MPCNodeSettings
from dkmpc_controller.testing.fake_model import MECHANICS, FakeKoopmanModel


def make_loop(**cfg):
    m = FakeKoopmanModel(seed=0)
    mpc = KoopmanMPC(m, MPCConfig(**{**MECHANICS, 'horizon': 5, 'u_init_kpa': 3.0, **cfg}))
    loop = ControlLoop(mpc, dt=0.05)
    x = m.denormalize_x(np.zeros(3))
    # a circle: the error never settles, so every tick plans on something new
    t = np.arange(0.0, 10.0, 0.05)
    loop.on_reference(ReferenceTrack(t, x + 0.02 * np.column_stack([np.cos(t), np.sin(t), 0 * t])))
    return loop, m, x


def run(loop, m, x, ticks, t0=0.0, log=None):
    """Closed loop on the fake model's own prediction, one pose per tick."""
    t = t0
    for _ in range(ticks):
        loop.on_pose(t, x, t)
        u, rep = loop.tick(t + 0.01)
        x = m.predict(x, [u])[0]
        if log is not None:
            log.append((u, rep))
        t += 0.05
    return x, t


def test_a_change_staged_before_the_first_tick_runs_as_if_built_with_it():
    fresh, m, x = make_loop(q=[300.0], r_rate=[3.0])
    tuned, _, _ = make_loop()
    tuned.stage(tuned.mpc.retune(replace(tuned.mpc.cfg, q=[300.0], r_rate=[3.0])), names=['q', 'r_rate'])
    a, b = [], []
    run(fresh, m, x, 20, log=a)
    run(tuned, m, x, 20, log=b)
    for (ua, ra), (ub, rb) in zip(a, b):
        np.testing.assert_allclose(ub, ua, atol=1e-9)
        assert rb.cost == pytest.approx(ra.cost, rel=1e-9)
    assert b[0][1].status.text() == 'solved; retuned: q, r_rate' and b[1][1].status.text() == 'solved'


def test_nothing_changes_until_the_next_tick_then_the_cost_does():
    loop, m, x = make_loop()
    twin, _, _ = make_loop()
    x, t = run(loop, m, x, 10)
    run(twin, m, m.denormalize_x(np.zeros(3)), 10)
    before = loop.mpc.condensed
    loop.stage(loop.mpc.retune(replace(loop.mpc.cfg, q=[1000.0])), names=['q'])
    assert loop.mpc.condensed is before and loop.mpc.cfg.q == [100.0]     # staged, not yet in use
    a, b = [], []
    run(loop, m, x, 1, t, log=a)
    run(twin, m, x, 1, t, log=b)
    assert loop.mpc.cfg.q == [1000.0] and loop.mpc.condensed is not before
    assert a[0][1].status.text() == 'solved; retuned: q'
    # the same state: 10x the tracking weight shows in the cost of that very tick (the optimum moves
    # towards the reference, so the cost grows less than 10x: 1.6x here)
    assert a[0][1].cost > 1.3 * b[0][1].cost


def test_the_plan_buffer_and_integral_carry_over():
    loop, m, x = make_loop(offset_free='integral', integral_gain=0.05)
    x, t = run(loop, m, x, 15)
    mpc = loop.mpc
    integral, plan, inputs = mpc.estimator.integral.copy(), mpc.state.plan.copy(), list(mpc.buffer.inputs)
    assert np.any(integral != 0)
    tuning = mpc.retune(replace(mpc.cfg, integral_gain=0.1, integral_limit_m=0.5))
    mpc.swap(tuning)
    assert mpc.estimator.gain == 0.1
    np.testing.assert_array_equal(mpc.estimator.integral, integral)     # goes on, not from zero
    np.testing.assert_array_equal(mpc.state.plan, plan)
    assert all(np.array_equal(a, b) for a, b in zip(mpc.buffer.inputs, inputs))


def test_a_weight_change_keeps_the_running_estimator():
    loop, m, x = make_loop(offset_free='integral')
    run(loop, m, x, 5)
    est = loop.mpc.estimator
    loop.mpc.swap(loop.mpc.retune(replace(loop.mpc.cfg, r=[0.5])))
    assert loop.mpc.estimator is est


def test_the_kalman_gain_is_rebuilt_and_its_estimate_carried():
    loop, m, x = make_loop(offset_free='kalman', observer_disturbance='output')
    run(loop, m, x, 10)
    mpc = loop.mpc
    L, state = mpc.estimator.L.copy(), mpc.estimator.x.copy()
    mpc.swap(mpc.retune(replace(mpc.cfg, observer_tip_noise_m=5e-3)))
    assert not np.allclose(mpc.estimator.L, L)
    np.testing.assert_array_equal(mpc.estimator.x, state)


def test_the_reference_lead_changes_at_the_next_tick():
    loop, m, x = make_loop()
    run(loop, m, x, 2)
    loop.stage(reference_lead_s=0.3, names=['reference_lead_s'])
    loop.stage(loop.mpc.retune(replace(loop.mpc.cfg, q=[50.0])), names=['q'])    # a second change adds to it
    assert loop.reference_lead_s == 0.0
    log = []
    run(loop, m, x, 1, 1.0, log)
    assert loop.reference_lead_s == 0.3 and loop.mpc.cfg.q == [50.0]
    assert log[0][1].status.text() == 'solved; retuned: reference_lead_s, q'


def test_what_may_not_change_is_refused_and_the_running_mpc_untouched():
    loop, _, _ = make_loop()
    mpc = loop.mpc
    cfg, condensed = mpc.cfg, mpc.condensed
    with pytest.raises(ValueError, match='^horizon cannot change while the controller runs$'):
        mpc.retune(replace(cfg, horizon=7))
    with pytest.raises(ValueError, match=r'^u_max_kpa cannot change'):
        mpc.retune(replace(cfg, u_max_kpa=30.0))
    with pytest.raises(ValueError, match=r'q \(cost tip: one value or n_tip values\): expected a scalar or 3'):
        mpc.retune(replace(cfg, q=[1.0, 2.0]))
    assert mpc.cfg is cfg and mpc.condensed is condensed


def test_the_writable_fields_are_the_weights_the_gains_and_the_lead():
    writable = {f for f, leaf in MPCNodeSettings.__dataclass_fields__.items()
                if not leaf.metadata.get('read_only', True)}
    assert set(LIVE) <= writable and writable - set(LIVE) == {'reference_lead_s'}
    assert {'q', 'r', 'r_rate', 'terminal_weight', 'integral_gain', 'disturbance_gain',
            'observer_tip_noise_m'} <= writable
    # what fixes the QP's size, the model, the topics and the limits that protect the arm stays read-only
    assert not writable & {'horizon', 'model', 'solver', 'u_min_kpa', 'u_max_kpa', 'pose_limit_m',
                           'pose_margin_m', 'control_rate_hz', 'hold_timeout_s', 'pose_timeout_s',
                           'command_topic', 'tip_topic'}
