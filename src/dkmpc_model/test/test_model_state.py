"""State options: past inputs (--input-history) and measured pressures (--pressure-topic), from the
bag through training to the model file and the controller's state."""
import numpy as np
import pytest

from dkmpc_common import topics
from dkmpc_model.data.dataset import DatasetError, Segment, Trajectories
from dkmpc_model.data.loading import align_samples, load_bags
from dkmpc_model.models.koopman_model import load_model
from dkmpc_model.models.state import StateSpec, stack_state, with_state

PT = topics.resolved(topics.PRESSURE_STATE)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """A collect_sim bag with pressure states, and one whose state topic has another name."""
    from dkmpc_model.data.collect_sim import collect
    d = tmp_path_factory.mktemp('state_bags')
    collect(d / 'with', 400, seed=5, progress=False)
    collect(d / 'without', 400, seed=6, progress=False,
            topics=(topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_CMD), '/elsewhere/state'))
    return d / 'with', d / 'without'


def test_pressures_pair_with_the_last_state_at_or_before_each_sample():
    ms = lambda v: (np.asarray(v) * 1e6).astype(np.int64)
    t = ms([0, 50, 100, 150, 200])
    X = np.arange(5.0)[:, None] * np.ones(3)
    cmd = ms([-10, 40, 90, 140, 190])
    U = np.arange(5.0)[:, None] * np.ones(2)
    p_ns = ms([0, 49, 100, 199])          # none for 150 within 75 ms? 150 - 100 = 50: yes; 200: 199
    P = np.array([[10.0], [11.0], [12.0], [13.0]])
    segs, info = align_samples(t, X, cmd, U, pressure=(p_ns, P, None))
    assert len(segs) == 1 and info['no_pressure'] == 0
    np.testing.assert_array_equal(segs[0].x[:, 3], [10, 11, 12, 12, 13])
    # a sample whose last pressure is older than the limit is a dropout
    segs, info = align_samples(t, X, cmd, U, pressure=(ms([0, 49]), P[:2], 0.06))
    assert info['no_pressure'] == 2 and [len(s.x) for s in segs] == [3]


def test_state_stacking_tips_pressures_and_past_inputs():
    x = np.hstack([np.arange(6.0)[:, None] * [1, 1, 1], 100 + np.arange(6.0)[:, None]])   # tip 3, p 1
    u = 1000 + np.arange(5.0)[:, None] * [1, 1]
    seg = Segment(x, u, np.arange(6) * 0.05, 'b')
    spec = StateSpec(3, history=1, n_pressure=1, input_history=2, n_u=2)
    s = stack_state(seg, spec)
    assert spec.n_x == 3 * 2 + 1 + 2 * 2 and s.x.shape == (4, spec.n_x) and len(s.u) == 3
    # state at sample k = 2: tip_2, tip_1, p_2, u_1, u_0
    np.testing.assert_array_equal(s.x[0], [2, 2, 2, 1, 1, 1, 102, 1001, 1001, 1000, 1000])
    np.testing.assert_array_equal(s.u[0], u[2])
    tr = with_state(Trajectories([seg], 4, 2, 0.05, n_pressure=1), 1, 2)
    assert tr.n_x == 11 and tr.n_tuples == 3


def test_a_bag_without_the_pressure_topic_is_an_error_naming_bag_and_topic(bags):
    _, without = bags
    with pytest.raises(DatasetError) as e:
        load_bags([without], pressure_topic=PT)
    assert str(without) in str(e.value) and f"'{PT}'" in str(e.value)


def test_train_with_inputs_and_pressures_end_to_end(bags, tmp_path, capsys):
    from dkmpc_model import score_cli, train_cli
    with_p, without = bags
    out = tmp_path / 'm.npz'
    rbf = ['--kind', 'rbf', '--centers', '20', '--no-progress']
    assert train_cli.main([str(with_p), '--out', str(out), '--history', '1', '--input-history', '2',
                           '--pressure-topic', PT, *rbf]) == 0
    m = load_model(out)
    assert (m.history, m.input_history, m.n_pressure, m.n_tip) == (1, 2, 9, 3)
    assert m.n_x == 6 + 9 + 18 and m.metadata['pressure_topic'] == PT
    x = m.state_of(np.full((2, 3), [0, 0, 0.45]), np.full(9, 10.0), np.full((2, 9), 10.0))
    assert x.shape == (m.n_x,) and np.isfinite(m.encode(x)).all()
    with pytest.raises(ValueError, match='pressure'):
        m.state_of(np.full((2, 3), [0, 0, 0.45]), None, np.full((2, 9), 10.0))
    assert score_cli.main(['--model', str(out), str(with_p)]) == 0       # pairs the pressures itself
    capsys.readouterr()
    # an explicit pressure topic the bag lacks: an error naming bag and topic
    assert train_cli.main([str(without), '--out', str(tmp_path / 'x.npz'), '--pressure-topic', PT, *rbf]) == 2
    err = capsys.readouterr().err
    assert str(without) in err and PT in err and not (tmp_path / 'x.npz').exists()
    # the paper's state is one option away
    assert train_cli.main([str(with_p), '--out', str(out), '--paper-state', *rbf]) == 0
    m = load_model(out)
    assert (m.n_x, m.history, m.input_history, m.n_pressure) == (3, 0, 0, 0)


@pytest.mark.parametrize('spec', [StateSpec(3, 2, 0, 2, 9), StateSpec(3, 1, 9, 2, 9), StateSpec(3, 0, 0, 0, 9),
                                  StateSpec(3, 2, 0, 0, 9)])
def test_the_online_state_buffer_builds_what_training_stacked_to_the_bit(bags, spec):
    """Parity of train and serve: a recorded bag replayed sample by sample through the controller's
    StateBuffer (push the tip, read the state, push the command sent) gives every row that training's
    stack_state built for the same sample, bit for bit; dropped frames (a tip seen again) are not new
    samples."""
    from dkmpc_model.models.state import StateBuffer
    with_p, _ = bags
    trajs = load_bags([with_p], pressure_topic=PT if spec.n_pressure else None)
    seg = trajs.segments[0]
    stacked = stack_state(seg, spec)
    buf = StateBuffer(spec, seg.u[0])
    rows = []
    for k in range(len(seg.x)):
        buf.push_tip(seg.x[k, :3])
        if k % 7 == 3:
            buf.push_tip(seg.x[k, :3], fresh=False)      # the same frame again
        rows.append(buf.state(0, seg.x[k, 3:3 + spec.n_pressure] if spec.n_pressure else None))
        if k < len(seg.u):
            buf.push_input(seg.u[k])
    online = np.array(rows[spec.start:])
    assert online.shape == stacked.x.shape
    np.testing.assert_array_equal(online, stacked.x)
    # with latency: the `delay` newest commands are not yet in the state of the newest sample
    buf.push_input(seg.u[-1] + 1.0)
    np.testing.assert_array_equal(buf.state(1, seg.x[-1, 3:3 + spec.n_pressure] if spec.n_pressure else None),
                                  rows[-1])


def test_the_state_spec_groups_points_and_rows_as_stack_state_builds_them():
    """The encoder service's grouping (StateSpec.states_of_tips, rows, tips_of) is the training state's."""
    tips = np.arange(18.0).reshape(6, 3)
    spec = StateSpec(3, history=2, n_u=2)
    st = stack_state(Segment(tips, np.zeros((5, 2)), np.arange(6) * 0.05, 'b'), spec)
    # each row's tips newest first: the points a client sends, in groups of history + 1
    points = spec.tips_of(st.x)
    np.testing.assert_array_equal(points[:3], tips[[2, 1, 0]])
    np.testing.assert_array_equal(spec.states_of_tips(points), st.x)
    np.testing.assert_array_equal(spec.rows(st.x.ravel()), st.x)
    with pytest.raises(ValueError, match=r'model m has history 2: send groups of 3 points \(newest first\), got 4'):
        spec.states_of_tips(points[:4], 'model m')
    with pytest.raises(ValueError, match=r'states has 10 values, not whole rows of the state size n_x = 9'):
        spec.rows(np.zeros(10))
    full = StateSpec(3, history=1, n_pressure=9, input_history=1, n_u=9)
    assert full.layout() == ('2 x 3 tip values newest first, then 9 pressures kPa, then 1 x 9 previous '
                             'inputs kPa newest first')
    assert StateSpec(2).layout() == '1 x 2 tip values newest first'
    with pytest.raises(ValueError, match=r'has a state of n_x = 24 \(.*9 pressures.*\): send it in states'):
        full.states_of_tips(np.zeros((2, 3)))
    x = full.assemble(np.ones((2, 3)), np.full(9, 5.0), np.full((1, 9), 7.0))
    np.testing.assert_array_equal(full.tips_of(x[None, :]), np.ones((2, 3)))
