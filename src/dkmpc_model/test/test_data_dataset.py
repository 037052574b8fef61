"""The training-data loader: real bags in tmp dirs, the alignment rule, dropouts, scaling, splits, errors."""
import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_model.data import message_fields as mf
from dkmpc_model.data.bag_io import BagWriter, register_package, typestore
from dkmpc_model.data.dataset import DatasetError, Segment, Trajectories
from dkmpc_model.data.loading import STANDARD_TYPES, align_samples, load_bags
from dkmpc_model.data.splits import split_blocks
from dkmpc_model.models.scaling import ScalingWarning

BAG = typestore().types   # rosbags message classes (dkmpc_common.conversions types=)

TIP, CMD = topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_CMD)
T0 = 1_700_000_000_000_000_000      # an epoch-like start, ns
P = 50_000_000                      # 20 Hz tracker period, ns
LAT = 20_000_000                    # tracker latency (log time = stamp + latency)


def ms(x):
    return int(round(x * 1e6))


def write_bag(path, tips, cmds, storage='mcap', late=None, extra=()):
    """tips: [(stamp_ns, xyz)], cmds: [(stamp_ns, pressures)]; log time = stamp (+ latency for tips,
    + late[i] more for tip i)."""
    late = late or {}
    with BagWriter(path, storage) as w:
        for i, (st, xyz) in enumerate(tips):
            w.write(TIP, mf.TIP_TYPE, cv.point_stamped(xyz, st, 'chordata_base', types=BAG), st + LAT + late.get(i, 0))
        for st, p in cmds:
            w.write(CMD, mf.COMMAND_TYPE, cv.pressure_command(p, st, types=BAG), st)
        for topic, msgtype, msg, log in extra:
            w.write(topic, msgtype, msg, log)
    return path


def ramp_data(n=40, n_u=9, dropout_at=(), cmd_every=3, seed=0):
    rng = np.random.default_rng(seed)
    tips = [(T0 + k * P, rng.normal(size=3) * 0.01 + [0, 0, 0.45]) for k in range(n) if k not in dropout_at]
    cmds = [(T0 + k * P + ms(30), rng.uniform(0, 40, n_u)) for k in range(-1, n, cmd_every)]
    return tips, cmds


def expected_u(tip_stamp_next, cmds):
    best = None
    for st, p in sorted(cmds, key=lambda c: c[0]):
        if st < tip_stamp_next:
            best = p
    return best


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip_tuples_follow_the_rule(tmp_path, storage):
    tips, cmds = ramp_data()
    bag = write_bag(tmp_path / 'bag', tips, cmds, storage)
    tr = load_bags([bag])
    assert (tr.n_x, tr.n_u) == (3, 9)
    assert tr.n_tuples == len(tips) - 1 and len(tr.segments) == 1
    assert tr.dt == pytest.approx(0.05)
    assert tr.x_names == ['point.x', 'point.y', 'point.z']
    X, U, Xn = tr.tuples()
    for k in range(len(tips) - 1):
        np.testing.assert_allclose(X[k], tips[k][1])
        np.testing.assert_allclose(Xn[k], tips[k + 1][1])
        np.testing.assert_allclose(U[k], expected_u(tips[k + 1][0], cmds))
    np.testing.assert_allclose(tr.segments[0].t, [t / 1e9 for t, _ in tips])
    assert tr.sources[0]['path'] == str(bag) and tr.bags == [str(bag)]


def test_alignment_rule_on_hand_made_stamps():
    t = np.array([0, 50, 100, 150, 200]) * 1_000_000
    X = np.arange(5.0)[:, None] * [1.0, 2.0]
    # commands: A before everything, B inside (0, 50), C exactly at 100 (not before t_2), D in (150, 200)
    cs = np.array([-10, 30, 100, 170]) * 1_000_000
    U = np.array([[1.0], [2.0], [3.0], [4.0]])
    segs, info = align_samples(t, X, cs, U)
    assert len(segs) == 1
    # u_0: last before 50 -> B; u_1: last before 100 -> B (C is stamped at 100 itself);
    # u_2: last before 150 -> C; u_3: last before 200 -> D
    np.testing.assert_array_equal(segs[0].u[:, 0], [2, 2, 3, 4])
    # the older rule (last command stamped <= t_k) for comparison: A, B, C, C
    segs, _ = align_samples(t, X, cs, U, align='at_sample')
    np.testing.assert_array_equal(segs[0].u[:, 0], [1, 2, 3, 3])


def test_pairs_without_a_command_yet_are_dropped():
    t = np.array([0, 50, 100, 150]) * 1_000_000
    X = np.zeros((4, 1))
    cs = np.array([60]) * 1_000_000          # first command only after sample 1
    segs, info = align_samples(t, X, cs, np.ones((1, 2)))
    assert [s.n_tuples for s in segs] == [2]
    assert segs[0].t[0] == pytest.approx(0.05) and info['no_command'] == 1


def test_a_gap_of_exactly_1_5_periods_is_kept_and_a_longer_one_is_a_dropout():
    # median period 50 ms: 75 ms (1.5x) joins its samples, 76 ms cuts the segment
    t = np.array([0, 50, 100, 150, 225, 275, 325, 401, 451, 501]) * 1_000_000
    segs, info = align_samples(t, np.arange(10.0)[:, None], np.array([-10_000_000]), np.ones((1, 1)))
    assert [s.n_tuples for s in segs] == [6, 2] and info['dropouts'] == 1
    np.testing.assert_array_equal(segs[1].x[:, 0], [7, 8, 9])
    segs, info = align_samples(t, np.arange(10.0)[:, None], np.array([-10_000_000]), np.ones((1, 1)),
                               gap_factor=1.6)
    assert [s.n_tuples for s in segs] == [9] and info['dropouts'] == 0


def test_dropouts_split_segments_and_nothing_is_interpolated(tmp_path):
    tips, cmds = ramp_data(n=30, dropout_at=(10, 20, 21))
    tr = load_bags(write_bag(tmp_path / 'b', tips, cmds))
    # samples 0..9 | 11..19 | 22..29  -> 9 + 8 + 7 tuples
    assert [s.n_tuples for s in tr.segments] == [9, 8, 7]
    assert tr.sources[0]['dropouts'] == 2
    for s in tr.segments:
        assert np.allclose(np.diff(s.t), 0.05)
    X, _, Xn = tr.tuples()
    got = {tuple(np.round(x, 12)) for x in X} | {tuple(np.round(x, 12)) for x in Xn}
    have = {tuple(np.round(xyz, 12)) for _, xyz in tips}
    assert got <= have                       # every value is a measured sample, none made up


def test_out_of_order_and_repeated_stamps(tmp_path):
    tips, cmds = ramp_data(n=20)
    late = {5: ms(80), 12: ms(180)}                  # 5 arrives after 6, 12 after 13..15
    dup = (tips[8][0], np.array([9.0, 9.0, 9.0]))    # a repeated stamp, received later: ignored
    late[20] = ms(300)
    bag = write_bag(tmp_path / 'b', tips + [dup], cmds, late=late)
    tr = load_bags(bag)
    ref = load_bags(write_bag(tmp_path / 'ref', tips, cmds))
    assert tr.sources[0]['out_of_order'] >= 2 and tr.sources[0]['duplicates'] == 1
    for a, b in zip(tr.tuples(), ref.tuples()):
        np.testing.assert_array_equal(a, b)


def test_multiple_bags_never_join_segments(tmp_path):
    tips, cmds = ramp_data(n=15)
    b1 = write_bag(tmp_path / 'one', tips, cmds)
    # the second bag continues in time exactly one period later: still a separate segment
    tips2 = [(st + 15 * P, xyz) for st, xyz in tips]
    cmds2 = [(st + 15 * P, p) for st, p in cmds]
    b2 = write_bag(tmp_path / 'two', tips2, cmds2, storage='sqlite3')
    tr = load_bags([b1, b2])
    assert [s.bag for s in tr.segments] == [str(b1), str(b2)]
    assert tr.n_tuples == 28
    Xw, Uw = tr.windows(14)
    assert Xw.shape == (2, 15, 3) and Uw.shape == (2, 14, 9)


def test_windows_stay_inside_segments(tmp_path):
    tips, cmds = ramp_data(n=40, dropout_at=(12,))
    tr = load_bags(write_bag(tmp_path / 'b', tips, cmds))
    m = 5
    Xw, Uw = tr.windows(m)
    assert Xw.shape == ((11 - m + 1) + (26 - m + 1), m + 1, 3) and Uw.shape[1:] == (m, 9)
    X, U, Xn = tr.tuples()
    lookup = {tuple(x): i for i, x in enumerate(X)}
    for xw, uw in zip(Xw, Uw):
        i = lookup[tuple(xw[0])]
        np.testing.assert_array_equal(xw[1:], Xn[i:i + m])     # consecutive: no dropout inside
        np.testing.assert_array_equal(uw, U[i:i + m])
    assert tr.windows(100)[0].shape == (0, 101, 3)
    with pytest.raises(DatasetError, match='m must be >= 1'):
        tr.windows(0)


def _planar_store():
    ts = get_typestore(Stores.ROS2_JAZZY)
    register_package(ts, 'dkmpc_msgs')
    ts.register(get_types_from_msg('std_msgs/Header header\nfloat64 x\nfloat64 y\n', 'test_msgs/msg/PlanarPoint'))
    return ts


def test_dimensions_come_from_the_data(tmp_path):
    ts = _planar_store()
    typ = ts.types['test_msgs/msg/PlanarPoint']
    with BagWriter(tmp_path / 'planar', 'mcap', ts=ts) as w:
        for k in range(12):
            st = T0 + k * P
            w.write('/arm/tip2d', 'test_msgs/msg/PlanarPoint', typ(header=cv.header(st, 'b', types=ts.types), x=k * 1.0, y=-k * 1.0),
                    st)
            w.write('/arm/cmd', mf.COMMAND_TYPE, cv.pressure_command([k, 2 * k, 3 * k], st + ms(10), types=ts.types), st + ms(10))
    tr = load_bags(tmp_path / 'planar', tip_topic='/arm/tip2d', command_topic='/arm/cmd')
    assert (tr.n_x, tr.n_u, tr.n_tuples) == (2, 3, 11)
    X, U, Xn = tr.tuples()
    np.testing.assert_array_equal(X[:, 0], np.arange(11.0))
    np.testing.assert_array_equal(U[:, 2], 3 * np.arange(11.0))        # command k stamped in (t_k, t_k+1)
    # choosing fields: a planar view of a PointStamped bag, 12 channels
    tips, cmds = ramp_data(n=10, n_u=12)
    tr = load_bags(write_bag(tmp_path / 'b12', tips, cmds), tip_fields=['point.x', 'point.y'])
    assert (tr.n_x, tr.n_u) == (2, 12)
    with pytest.raises(DatasetError, match=r"no float field 'point.w'.*point.x"):
        load_bags(tmp_path / 'b12', tip_fields=['point.w'])


def test_a_tip_without_header_uses_the_log_time(tmp_path):
    ts = typestore()
    pose = ts.types['geometry_msgs/msg/Pose2D']
    with BagWriter(tmp_path / 'b', 'mcap') as w:
        for k in range(8):
            w.write('/tip2d', 'geometry_msgs/msg/Pose2D', pose(x=k * 0.01, y=0.0, theta=0.0), T0 + k * P)
            w.write(CMD, mf.COMMAND_TYPE, cv.pressure_command([float(k)], T0 + k * P + ms(5), types=BAG), T0 + k * P + ms(5))
    tr = load_bags(tmp_path / 'b', tip_topic='/tip2d', tip_fields=['x', 'y'])
    assert (tr.n_x, tr.n_u, tr.n_tuples) == (2, 1, 7) and tr.dt == pytest.approx(0.05)
    assert tr.sources[0]['stamps_from_log_time'] == ['/tip2d']
    np.testing.assert_array_equal(tr.tuples()[1][:, 0], np.arange(7.0))


def test_bags_with_different_dimensions_are_refused(tmp_path):
    t1, c1 = ramp_data(n=10, n_u=9)
    t2, c2 = ramp_data(n=10, n_u=3)
    b1, b2 = write_bag(tmp_path / 'a', t1, c1), write_bag(tmp_path / 'b', t2, c2)
    with pytest.raises(DatasetError, match=r'bag .*b has n_x=3, n_u=3.*n_u=9'):
        load_bags([b1, b2])


def test_channel_count_changing_inside_a_bag_is_named(tmp_path):
    tips, cmds = ramp_data(n=10)
    cmds[2] = (cmds[2][0], np.ones(8))
    with pytest.raises(DatasetError, match=r"pressure_cmd', message 2: field 'pressures_kpa' has 8 values"):
        load_bags(write_bag(tmp_path / 'b', tips, cmds))


# --- errors ----------------------------------------------------------------------------------
def test_missing_bag_is_named(tmp_path):
    with pytest.raises(DatasetError, match=r'bag .*nope does not exist'):
        load_bags([tmp_path / 'nope'])
    with pytest.raises(DatasetError, match='no bags given'):
        load_bags([])


def test_unreadable_bag_is_named(tmp_path):
    bad = tmp_path / 'broken'
    bad.mkdir()
    (bad / 'metadata.yaml').write_text('this: [is not a bag\n')
    with pytest.raises(DatasetError, match=r'cannot read bag .*broken'):
        load_bags(bad)
    empty = tmp_path / 'empty_dir'
    empty.mkdir()
    with pytest.raises(DatasetError, match=r'cannot read bag .*empty_dir'):
        load_bags(empty)


def test_missing_topic_lists_the_bag_topics(tmp_path):
    tips, cmds = ramp_data(n=5)
    bag = write_bag(tmp_path / 'b', tips, cmds)
    with pytest.raises(DatasetError) as e:
        load_bags(bag, command_topic='/other/cmd')
    msg = str(e.value)
    assert "no topic '/other/cmd'" in msg and '/chordata/tip (geometry_msgs/msg/PointStamped)' in msg
    assert str(bag) in msg and topics.resolved(topics.PRESSURE_CMD) in msg


def test_nan_in_the_data_is_counted_and_located(tmp_path):
    tips, cmds = ramp_data(n=20)
    for k in (4, 9, 10):
        tips[k] = (tips[k][0], np.array([np.nan, 0.0, 0.4]))
    bag = write_bag(tmp_path / 'b', tips, cmds)
    with pytest.raises(DatasetError, match=r"topic '/chordata/tip': 3 of 20 messages hold NaN.*#4 \(stamp"):
        load_bags(bag)
    tr = load_bags(bag, on_nan='drop')          # or treat them as dropouts
    assert [s.n_tuples for s in tr.segments] == [3, 3, 8]
    assert np.isfinite(tr.tuples()[0]).all()


def test_too_few_samples(tmp_path):
    tips, cmds = ramp_data(n=1)
    with pytest.raises(DatasetError, match='at least 2 samples'):
        load_bags(write_bag(tmp_path / 'b', tips, cmds))
    tips, cmds = ramp_data(n=30)
    tr = load_bags(write_bag(tmp_path / 'c', tips, cmds))
    with pytest.raises(DatasetError, match='too few samples for the split: 29 tuples'):
        split_blocks(tr, n_blocks=20)
    with pytest.raises(DatasetError, match='usable tuples'):
        load_bags(tmp_path / 'c', min_tuples=1000)


# --- scaling ---------------------------------------------------------------------------------
def test_fit_scalers_cover_every_state_and_command():
    seg = Segment(np.array([[0.0, 0.45], [1.0, 0.45], [3.0, 0.45]]), np.array([[0.0], [40.0]]),
                  np.array([0.0, 0.05, 0.1]), 'b')
    tr = Trajectories([seg], 2, 1, 0.05, x_names=['point.x', 'point.z'], u_names=['p0'])
    with pytest.warns(ScalingWarning, match='point.z = 0.45'):     # named after the data's fields
        sx, su = tr.fit_scalers()
    assert sx.lo.tolist() == [0.0, pytest.approx(-0.55)] and sx.hi.tolist() == [3.0, pytest.approx(1.45)]
    assert sx.transform(seg.x)[:, 1].tolist() == [0.0] * 3                 # x_{k+1} included: 3.0
    assert su.transform(seg.u).ravel().tolist() == [-1.0, 1.0]


# --- splits ----------------------------------------------------------------------------------
def _long_trajs(n=2001, dropouts=(500, 1400)):
    t = np.arange(n, dtype=np.int64) * P
    keep = np.ones(n, dtype=bool)
    keep[list(dropouts)] = False
    X = np.column_stack([np.arange(n), np.zeros(n), np.ones(n)]).astype(float)
    segs, _ = align_samples(t[keep], X[keep], t - ms(25), np.arange(n, dtype=float)[:, None] * np.ones(9))
    return Trajectories(segs, 3, 9, 0.05, TIP, CMD)


def test_split_blocks_are_contiguous_disjoint_and_seeded():
    tr = _long_trajs()
    train, val, test = split_blocks(tr, (0.7, 0.15, 0.15), seed=3, n_blocks=20)
    sets = [set(np.concatenate([s.x[:, 0] for s in p.segments]).tolist()) for p in (train, val, test)]
    assert not (sets[0] & sets[1]) and not (sets[0] & sets[2]) and not (sets[1] & sets[2])
    fr = np.array([p.n_tuples for p in (train, val, test)]) / tr.n_tuples
    np.testing.assert_allclose(fr, [0.7, 0.15, 0.15], atol=0.01)
    for p in (train, val, test):
        for s in p.segments:                      # contiguous inside each segment
            assert np.all(np.diff(s.x[:, 0]) == 1)
        assert p.n_x == 3 and p.n_u == 9 and p.dt == 0.05
    # seeded: same seed same split, other seed other split
    again = split_blocks(tr, (0.7, 0.15, 0.15), seed=3, n_blocks=20)
    np.testing.assert_array_equal(again[2].tuples()[0], test.tuples()[0])
    other = split_blocks(tr, (0.7, 0.15, 0.15), seed=4, n_blocks=20)
    assert not np.array_equal(other[2].tuples()[0], test.tuples()[0])
    # no window crosses a split: windows of the parts are windows of the whole
    whole = {tuple(w[:, 0]) for w in tr.windows(10)[0]}
    for p in (train, val, test):
        assert {tuple(w[:, 0]) for w in p.windows(10)[0]} <= whole


def test_split_fraction_errors():
    tr = _long_trajs(300, ())
    with pytest.raises(DatasetError, match='sum to 1'):
        split_blocks(tr, (0.7, 0.2, 0.2))
    with pytest.raises(DatasetError, match='three non-negative'):
        split_blocks(tr, (0.7, 0.3))
    train, val, test = split_blocks(tr, (0.8, 0.2, 0.0), n_blocks=10)
    assert test.n_tuples == 0 and val.n_tuples > 0


def test_segment_shapes_are_checked():
    with pytest.raises(DatasetError, match='lengths disagree'):
        Segment(np.zeros((4, 3)), np.zeros((4, 9)), np.zeros(4), 'b')
    s = Segment(np.zeros((4, 3)), np.zeros((3, 9)), np.zeros(4), 'b')
    assert s.n_tuples == 3


def test_typestore_knows_the_workspace_messages():
    ts = typestore()
    assert {mf.COMMAND_TYPE, mf.STATE_TYPE, 'dkmpc_msgs/msg/ControllerStatus'} <= set(ts.types)


def test_a_tip_of_another_type_needs_its_fields_named_where_types_are_expected(tmp_path):
    ts = _planar_store()
    typ = ts.types['test_msgs/msg/PlanarPoint']
    with BagWriter(tmp_path / 'planar', 'mcap', ts=ts) as w:
        for k in range(12):
            st = T0 + k * P
            w.write('/arm/tip2d', 'test_msgs/msg/PlanarPoint',
                    typ(header=cv.header(st, 'b', types=ts.types), x=k * 1.0, y=0.0), st)
            w.write(CMD, mf.COMMAND_TYPE, cv.pressure_command([1.0] * 9, st + ms(10), types=ts.types), st + ms(10))
    with pytest.raises(DatasetError, match=r"tip topic '/arm/tip2d' is test_msgs/msg/PlanarPoint, not "
                                           r'geometry_msgs/msg/PointStamped.*--tip-fields'):
        load_bags(tmp_path / 'planar', tip_topic='/arm/tip2d', expect_types=STANDARD_TYPES)
    tr = load_bags(tmp_path / 'planar', tip_topic='/arm/tip2d', tip_fields=['x', 'y'],
                   expect_types=STANDARD_TYPES)
    assert (tr.n_x, tr.n_u) == (2, 9)
