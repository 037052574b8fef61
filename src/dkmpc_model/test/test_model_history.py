"""The optional state with history: stacking, the artifact, scoring, and what it buys."""
import numpy as np
import pytest

from dkmpc_model.data.dataset import Segment, Trajectories
from dkmpc_model.data.splits import split_blocks
from dkmpc_model.models.koopman_model import KoopmanModel, load_model
from dkmpc_model.models.model_file import ModelFileError
from dkmpc_model.models.state import stack_segment, with_history
from dkmpc_model.training.rbf import RBFConfig, fit_rbf
from dkmpc_model.training.scoring import score


def ramp_segment(T=6):
    x = np.arange((T + 1) * 3, dtype=float).reshape(T + 1, 3)
    return Segment(x, np.arange(T * 2, dtype=float).reshape(T, 2), np.arange(T + 1) * 0.05, 'b')


def test_stacked_states_are_newest_first_and_shorter():
    seg = ramp_segment()
    s = stack_segment(seg, 2)
    assert s.x.shape == (5, 9) and s.u.shape == (4, 2) and len(s.t) == 5
    assert np.array_equal(s.x[0], np.concatenate([seg.x[2], seg.x[1], seg.x[0]]))
    assert np.array_equal(s.u[0], seg.u[2]) and s.t[0] == seg.t[2]
    assert stack_segment(seg, 0) is seg
    assert stack_segment(ramp_segment(2), 2) is None
    tr = with_history(Trajectories([seg, ramp_segment(2)], 3, 2, 0.05), 2)
    assert tr.n_x == 9 and len(tr.segments) == 1 and tr.n_tuples == 4
    with pytest.raises(ValueError, match='history'):
        with_history(tr, -1)


def test_artifact_records_history_and_stacks_states(tmp_path):
    rng = np.random.default_rng(0)
    x_rng = (np.zeros(6), np.ones(6))
    m = KoopmanModel.rbf(rng.uniform(-1, 1, (4, 6)), 0.5, np.eye(10), np.zeros((10, 2)),
                         np.hstack([np.eye(6), np.zeros((6, 4))]), x_rng, (np.zeros(2), np.ones(2)),
                         meta={'history': 1, 'n_tip': 3})
    back = load_model(m.save(tmp_path / 'h.npz'))
    assert (back.history, back.n_tip, back.n_x) == (1, 3, 6)
    recent = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    state = back.stack_history(recent)
    assert np.array_equal(state, recent.ravel()) and np.array_equal(back.tip_of(state), recent[0])
    with pytest.raises(ValueError, match=r'\(\.\.\., 2, 3\)'):
        back.stack_history(recent[:1])
    plain = KoopmanModel.rbf(np.zeros((0, 3)), 1.0, np.eye(3), np.zeros((3, 2)), np.eye(3),
                             (np.zeros(3), np.ones(3)), (np.zeros(2), np.ones(2)))
    assert plain.history == 0 and plain.n_tip == 3
    assert np.array_equal(plain.stack_history(recent[:1]), recent[0])
    with pytest.raises(ModelFileError, match='history'):
        KoopmanModel.rbf(np.zeros((0, 3)), 1.0, np.eye(3), np.zeros((3, 2)), np.eye(3),
                         (np.zeros(3), np.ones(3)), (np.zeros(2), np.ones(2)), meta={'history': 1})


@pytest.mark.slow
def test_history_state_predicts_the_simulated_arm_better(sim_trajs):
    """The measured reason for the option: one past sample tells the model how the tip moves."""
    results = {}
    for D in (0, 1):
        train, val, test = split_blocks(with_history(sim_trajs, D), seed=0, n_blocks=10)
        X, U, Xn = train.tuples()
        model = fit_rbf(X, U, Xn, *train.fit_scalers(), RBFConfig(n_centers=30),
                        meta={'history': D, 'n_tip': 3})
        raw_test = split_blocks(sim_trajs, seed=0, n_blocks=10)[2]
        results[D] = score(model, raw_test, steps=10)           # plain tips: stacked by score()
    assert results[1]['one_step_rmse_mm'] < 0.7 * results[0]['one_step_rmse_mm']
    assert results[1]['one_step_rmse_mm'] < results[1]['persistence_one_step_rmse_mm']


@pytest.fixture(scope='module')
def sim_trajs():
    from chordata_sim.simulator import Simulator
    sim = Simulator(seed=4)
    rng = np.random.default_rng(4)
    level, until = np.zeros(9), np.zeros(9)
    cmds, samples = [], []
    while len(samples) < 5001:
        due = until <= sim.t + 1e-9
        level[due] = rng.uniform(0, 40, size=due.sum())
        until[due] = sim.t + rng.uniform(0.3, 1.5, size=due.sum())
        cmds.append((sim.t, sim.command(level)))
        samples += sim.advance(sim.tracker_period)
    from dkmpc_model.data.loading import align_samples
    segs, _ = align_samples([int(round(s.stamp * 1e9)) for s in samples], [s.position for s in samples],
                            [int(round(t * 1e9)) for t, _ in cmds], [u for _, u in cmds], bag='sim')
    return Trajectories(segs, 3, 9, 0.05)
