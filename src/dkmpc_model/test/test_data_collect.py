"""collect_sim: the in-process simulator collector writes what a live recording would."""
import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from chordata_sim.config import SimConfig
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_model.collect_sim_cli import main
from dkmpc_model.data.collect_sim import collect, load_excite_config
from dkmpc_model.data.excitation import Excitation, ExcitationConfig, ExcitationError
from dkmpc_model.data.loading import load_bags

T0 = 1_800_000_000_000_000_000


def read_all(bag):
    out = {}
    with AnyReader([bag]) as r:
        for conn, log, raw in r.messages():
            out.setdefault(conn.topic, []).append((log, r.deserialize(raw, conn.msgtype)))
    return out


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_holds_exactly_the_tuples_asked_for(tmp_path, storage):
    cfg = SimConfig.from_dict({'tracker': {'dropout_rate': 0.1}})        # many dropouts
    res = collect(tmp_path / 'b', 300, seed=2, storage=storage, sim_config=cfg, start_ns=T0, progress=False)
    assert res['tuples'] == 300 and res['dropouts'] > 5
    tr = load_bags(tmp_path / 'b')
    assert tr.n_tuples == 300 and len(tr.segments) > 3 and (tr.n_x, tr.n_u) == (3, 9)
    assert tr.dt == pytest.approx(0.05)
    meta = yaml.safe_load((tmp_path / 'b' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['ros_distro'] == 'jazzy'


def test_stamps_log_times_and_contents_look_like_a_live_recording(tmp_path):
    exc_cfg = ExcitationConfig(hold_min_s=0.2, hold_max_s=0.6, final_kpa=[3.0])
    collect(tmp_path / 'b', 200, seed=5, excitation=exc_cfg, start_ns=T0, progress=False)
    msgs = read_all(tmp_path / 'b')
    assert set(msgs) == {topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_CMD), topics.resolved(topics.PRESSURE_STATE)}
    sim = SimConfig()
    period, lat = 1.0 / sim.tracker.rate_hz, sim.tracker.latency_s
    tips = msgs[topics.resolved(topics.TIP)]
    st = np.array([cv.stamp_ns(m) for _, m in tips])
    logs = np.array([log for log, _ in tips])
    np.testing.assert_allclose((logs - st) / 1e9, lat, atol=1e-9)       # delivered after the latency
    grid = (st - T0) / 1e9 / period
    np.testing.assert_allclose(grid, np.round(grid), atol=1e-6)          # measured on the frame grid
    assert all(m.header.frame_id == 'chordata_base' for _, m in tips)
    z = np.array([m.point.z for _, m in tips])
    assert 0.3 < z.mean() < 0.5                                          # an arm hanging down, in m
    cmds = msgs[topics.resolved(topics.PRESSURE_CMD)]
    cst = np.array([cv.stamp_ns(m) for _, m in cmds])
    np.testing.assert_array_equal(cst, [log for log, _ in cmds])
    np.testing.assert_allclose(np.diff(cst[:-1]) / 1e9, 0.05, atol=1e-9)
    phase = ((cst[0] - T0) / 1e9) % period
    assert 0 < phase < period                                            # not on the frame grid
    exc = Excitation(ExcitationConfig.from_dict({**exc_cfg.to_dict(), 'seed': 5}))
    for k, (_, m) in enumerate(cmds[:-1]):
        np.testing.assert_allclose(m.pressures_kpa, exc.command(k))
    np.testing.assert_allclose(cmds[-1][1].pressures_kpa, 3.0)             # the final pressure
    states = msgs[topics.resolved(topics.PRESSURE_STATE)]
    assert len(states) > 150
    p = np.array([m.pressures_kpa for _, m in states])
    sp = np.array([m.setpoints_kpa for _, m in states])
    assert p.shape[1] == 9 and np.abs(p - sp)[50:].mean() < 8.0          # pressures follow setpoints
    assert states[0][1].vented and states[0][1].status == 'vented: no command yet'
    assert not states[-1][1].vented and states[-1][1].status == 'ok'
    sst = np.array([cv.stamp_ns(m) for _, m in states])
    np.testing.assert_allclose(np.diff(sst) / 1e9, period, atol=1e-9)    # one per tracker period
    all_logs = [log for topic in msgs.values() for log, _ in topic]
    assert max(all_logs) - min(all_logs) < 15e9


def test_same_seed_same_bag_other_seed_other_bag(tmp_path):
    for name, seed in (('a', 1), ('b', 1), ('c', 2)):
        collect(tmp_path / name, 60, seed=seed, start_ns=T0, progress=False)
    a, b, c = (load_bags(tmp_path / n).tuples() for n in 'abc')
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[1], c[1])


def test_excite_yaml_settings_are_used(tmp_path):
    path = tmp_path / 'excite.yaml'
    path.write_text(yaml.safe_dump({'excite': {'ros__parameters': {
        'upper_kpa': [10.0], 'hold_min_s': 0.1, 'hold_max_s': 0.2, 'command_topic': '/x', 'duration_s': 1.0}}}))
    cfg = load_excite_config(path)
    assert cfg.upper_kpa == [10.0] and cfg.hold_max_s == 0.2
    collect(tmp_path / 'b', 100, excitation=cfg, start_ns=T0, progress=False)
    U = load_bags(tmp_path / 'b').tuples()[1]
    assert U.max() <= 10.0 and U.max() > 8.0          # runs past duration_s: stops at the tuple count
    path.write_text('excite:\n  ros__parameters:\n    hold_mx_s: 3\n')
    with pytest.raises(ExcitationError, match=r"excite.yaml: unknown parameter 'hold_mx_s' \(did you mean hold_max_s\?\)"):
        load_excite_config(path)


def test_command_line(tmp_path, capsys):
    assert main(['--tuples', '40', '--out', str(tmp_path / 'b'), '--no-progress', '--storage', 'sqlite3']) == 0
    assert 'collect_sim: 40 tuples' in capsys.readouterr().err
    assert load_bags(tmp_path / 'b').n_tuples == 40
    assert main(['--tuples', '40', '--out', str(tmp_path / 'b'), '--no-progress']) == 2
    assert 'exists already' in capsys.readouterr().err
    assert main(['--tuples', '0', '--out', str(tmp_path / 'c'), '--no-progress']) == 2
    assert '--tuples must be >= 1' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(['--help'])


def test_signal_option_picks_the_kind_of_excitation(tmp_path):
    jumps = {}
    for signal in ('random', 'multisine'):
        assert main(['--tuples', '300', '--out', str(tmp_path / signal), '--no-progress', '--signal', signal]) == 0
        U = load_bags(tmp_path / signal).tuples()[1]
        jumps[signal] = np.abs(np.diff(U, axis=0)).max()
    # the random levels jump by up to the range; the multisine moves at most 146 kPa/s, 7.3 kPa per
    # 50 ms command (twice that across a dropped tracker frame, where consecutive tuples are 100 ms apart)
    assert jumps['random'] > 20.0 and jumps['multisine'] < 15.0
