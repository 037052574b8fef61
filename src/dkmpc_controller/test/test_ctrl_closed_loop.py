"""Closed-loop regression on the simulator: DK-MPC tracks "O" with the small model of the
`small_models` fixture (conftest.py).

The model: 8,000 tuples from `collect_sim` (seed 3) and the paper's deep Koopman network
trained for 20 epochs (about 25 s on one core in all).  Measured with the default controller
settings on simulator seeds 0-3 (2026-12-13): mean error 0.93-1.21 mm with the integral
offset-free option (the default), 2.25-2.35 mm without it.  The thresholds leave room for
training that differs across machines: 2.0 mm (default) and 3.5 mm (no offset-free option);
an unstable or badly tuned controller gives tens of mm here.
"""
import numpy as np
import pytest

from dkmpc_controller.closed_loop_in_process import run_in_process
from dkmpc_controller.mpc import MPCConfig
from dkmpc_controller.trajectories import make_trajectory


@pytest.fixture(scope='module')
def small_deep_model(small_models):
    """The session's small deep model (conftest.py: 8,000 tuples, seed 3, 20 epochs)."""
    from dkmpc_model.models.koopman_model import load_model
    return load_model(str(small_models['deep']))


def test_dkmpc_tracks_O_on_the_simulator(small_deep_model):
    m = small_deep_model
    assert m.kind == 'deep'
    traj = make_trajectory('O')
    res = run_in_process(m, traj, MPCConfig(), seed=0)
    met = res.metrics()
    assert met['samples'] > 0.9 * len(traj[0])            # the tracker's samples over the whole path
    assert met['fallbacks'] == 0
    assert np.all((res.u >= 0.0) & (res.u <= 40.0))
    assert met['mean_error_mm'] < 2.0, met
    plain = run_in_process(m, traj, MPCConfig(offset_free='none', delay_source='fixed'), seed=0).metrics()
    assert plain['mean_error_mm'] < 3.5, plain
    # the same seed gives the same run (the simulator and the controller are deterministic)
    again = run_in_process(m, traj, MPCConfig(), seed=0).metrics()
    assert again['mean_error_mm'] == pytest.approx(met['mean_error_mm'], rel=1e-9)


def test_step_metrics_of_a_known_response():
    """A 60 mm step along x answered by a damped oscillation: overshoot, rise and settle by hand."""
    from dkmpc_controller.closed_loop_result import ClosedLoopResult
    t = np.arange(0, 6, 0.05)
    p0, p1 = np.array([0.0, 0.0, 0.45]), np.array([0.06, 0.0, 0.45])
    ref = np.where((t >= 1.0)[:, None], p1, p0)
    s = np.clip(t - 1.0, 0, None)
    x = 0.06 * (1 - np.exp(-3 * s) * np.cos(2 * np.pi * s)) * (t >= 1.0)      # overshoots, rings, settles
    tip = p0 + np.outer(x, [1.0, 0.0, 0.0])
    res = ClosedLoopResult(t=t, tip=tip, ref=ref, true_tip=tip, u=np.zeros((0, 9)), t_u=np.zeros(0),
                           step_s=np.zeros(0))
    (st,) = res.steps()
    k = t >= 1.0
    assert st['size_mm'] == pytest.approx(60.0)
    assert st['overshoot_mm'] == pytest.approx((x[k].max() - 0.06) * 1e3, abs=1e-9)
    assert st['rise_s'] == pytest.approx(t[k][np.argmax(x[k] >= 0.054)] - 1.0, abs=1e-9)
    last_out = np.flatnonzero(np.abs(x[k] - 0.06) > 0.001)[-1]
    assert st['settle_s'] == pytest.approx(t[k][last_out + 1] - 1.0, abs=1e-9)
    m = res.metrics()
    assert m['steps'] == 1 and m['settled_steps'] == 1 and m['overshoot_max_mm'] == pytest.approx(st['overshoot_mm'])
    assert st['settle_true_s'] == st['settle_s'] and m['settle_true_max_s'] == m['settle_max_s']
    res.tip = res.tip.copy()
    res.tip[-1] += [0.01, 0.0, 0.0]                 # measured out of the band at the end, the true tip not
    assert np.isnan(res.steps()[0]['settle_s']) and np.isnan(res.metrics()['settle_s'])
    assert res.steps()[0]['settle_true_s'] == st['settle_s']
    res.true_tip = np.full_like(tip, np.nan)        # unknown (a run over DDS): not settled, not 0
    assert np.isnan(res.steps()[0]['settle_true_s'])


def test_settling_ends_where_the_controller_sees_the_next_step():
    """A tip that leaves its set-point within preview_s of the next step (a controller that sees the
    step coming) has settled; one that leaves it earlier has not."""
    from dkmpc_controller.closed_loop_result import ClosedLoopResult
    t = np.arange(0, 4, 0.05)
    p0, p1, p2 = (np.array([x, 0.0, 0.45]) for x in (0.0, 0.06, 0.0))
    ref = np.where((t < 1.0)[:, None], p0, np.where((t < 3.0)[:, None], p1, p2))
    tip = ref.copy()
    tip[(t >= 1.0) & (t < 1.3)] = p0                 # reaches the set-point 0.3 s after the step
    tip[(t >= 2.7) & (t < 3.0)] = p1 + [-0.003, 0, 0]  # leaves it 0.3 s before the next one
    res = lambda preview: ClosedLoopResult(t=t, tip=tip, ref=ref, true_tip=tip, u=np.zeros((0, 9)),
                                           t_u=np.zeros(0), step_s=np.zeros(0), preview_s=preview)
    assert np.isnan(res(0.0).steps()[0]['settle_s'])
    assert res(0.5).steps()[0]['settle_s'] == pytest.approx(0.3, abs=1e-9)
    assert np.isnan(res(0.2).steps()[0]['settle_s'])


@pytest.mark.graph
def test_the_graph_faster_than_real_time_keeps_the_control_rate(small_models, tmp_path, monkeypatch):
    """evaluate --graph --real-time-factor 4: the sim publishes /clock 4x faster than real time, the mpc and
    the reference run on it; the arm still gets 20 commands per simulated second (a count, not a wall-clock
    figure: the mpc's timer once fired at 1/4-1/8 of its rate here), and "O" is tracked."""
    import json
    import tempfile

    from dkmpc_controller import evaluate_cli
    own_tmp = tmp_path / 'tmp'
    own_tmp.mkdir()
    monkeypatch.setattr(tempfile, 'tempdir', str(own_tmp))
    assert evaluate_cli.main(['--model', str(small_models['deep']), '--trajectory', 'O', '--graph',
                              '--real-time-factor', '4', '--no-plots', '--out', str(tmp_path)]) == 0
    assert not list(own_tmp.iterdir())            # the processes' logs of a run that worked are not left behind
    (row,) = json.loads((tmp_path / 'results.json').read_text())
    assert 17.0 <= row['commands_per_s'] <= 21.0, row
    assert row['mean_error_mm'] < 3.5, row
    # the mpc's own tick count (its /diagnostics): about one tick per command; missed deadlines a count of them
    assert 0.8 * row['commands_per_s'] * (row['samples'] / 20.0) <= row['ticks'], row
    assert 0 <= row['missed_deadlines'] <= row['ticks'], row
