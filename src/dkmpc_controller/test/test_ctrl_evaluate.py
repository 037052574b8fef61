"""evaluate in-process: Table I on stdout, results.json rows with the contract's fields, plots."""
import json

import numpy as np
import pytest

from dkmpc_controller import evaluate_cli

FIELDS = ('model', 'kind', 'trajectory', 'mean_error_mm', 'rmse_mm', 'p95_error_mm', 'max_error_mm',
          'step_p50_us', 'step_p99_us')


def rbf_artifact(path, seed):
    from dkmpc_model.models.koopman_model import KoopmanModel
    rng = np.random.default_rng(seed)
    n_c = 4
    nz = 3 + n_c
    A = rng.standard_normal((nz, nz))
    A = 0.9 * A / max(abs(np.linalg.eigvals(A)))
    KoopmanModel.rbf(rng.uniform(-1, 1, (n_c, 3)), 0.5, A, 0.2 * rng.standard_normal((nz, 9)),
                     np.hstack([np.eye(3), np.zeros((3, n_c))]),
                     (np.array([-0.1, -0.1, 0.43]), np.array([0.1, 0.1, 0.451])),
                     (np.zeros(9), np.full(9, 40.0))).save(str(path))
    return str(path)


@pytest.mark.slow
def test_evaluate_writes_rows_tables_and_plots(tmp_path, capsys):
    a, b = rbf_artifact(tmp_path / 'a.npz', 0), rbf_artifact(tmp_path / 'b.npz', 1)
    csv = tmp_path / 'short.csv'
    csv.write_text('t,x,y,z\n0,0,0.01,0.4485\n2,0.01,0.0,0.4485\n')
    rc = evaluate_cli.main(['--model', a, '--model', b, '--trajectory', f'{csv},O', '--out', str(tmp_path / 'out'),
                            '--settle', '0.5', '--set', 'horizon=5'])
    assert rc == 0
    out = capsys.readouterr().out
    assert 'Table I' in out and 'Avg.' in out
    rows = json.loads((tmp_path / 'out' / 'results.json').read_text())
    assert len(rows) == 4
    for r in rows:
        assert all(k in r for k in FIELDS), r.keys()
        assert r['kind'] == 'rbf' and r['config']['horizon'] == 5
        assert r['mean_error_mm'] <= r['rmse_mm'] <= r['max_error_mm'] + 1e-9
    assert {r['trajectory'] for r in rows} == {str(csv), 'O'}
    assert len({r['label'] for r in rows}) == 2                 # two K-MPC models told apart by id
    assert (tmp_path / 'out' / 'short.png').stat().st_size > 1000
    assert (tmp_path / 'out' / 'O.png').stat().st_size > 1000


def test_evaluate_errors_are_named(tmp_path, capsys):
    assert evaluate_cli.main(['--model', str(tmp_path / 'none.npz'), '--trajectory', 'O']) == 2
    assert 'none.npz' in capsys.readouterr().err
    a = rbf_artifact(tmp_path / 'a.npz', 0)
    assert evaluate_cli.main(['--model', a, '--trajectory', 'W', '--no-plots']) == 2
    assert 'unknown trajectory' in capsys.readouterr().err
    with pytest.raises(SystemExit, match=r"controller settings: unknown parameter 'horizonn' \(did you mean horizon\?\)"):
        evaluate_cli.main(['--model', a, '--trajectory', 'O', '--set', 'horizonn=3'])


def test_series_csv_sim_set_and_speed(tmp_path, capsys):
    a = rbf_artifact(tmp_path / 'a.npz', 0)
    args = ['--model', a, '--trajectory', 'circle', '--speed', '0.1', '--settle', '0.5', '--set', 'horizon=5',
            '--no-plots']
    assert evaluate_cli.main(args + ['--out', str(tmp_path / 'plain')]) == 0
    assert evaluate_cli.main(args + ['--out', str(tmp_path / 'heavy'), '--sim-set', 'arm.payload_kg=0.2']) == 0
    rows = [json.loads((tmp_path / d / 'results.json').read_text())[0] for d in ('plain', 'heavy')]
    assert rows[0]['speed_mps'] == 0.1 and rows[1]['sim_set'] == {'arm.payload_kg': '0.2'}
    assert rows[0]['mean_error_mm'] != rows[1]['mean_error_mm']          # another plant, another run
    path = tmp_path / 'plain' / 'series' / 'K-MPC_circle.csv'
    lines = path.read_text().splitlines()
    assert lines[0] == 't,x,y,z,x_ref,y_ref,z_ref'
    data = np.loadtxt(path, delimiter=',', skiprows=1)
    assert len(data) == rows[0]['samples']
    err = np.linalg.norm(data[:, 1:4] - data[:, 4:7], axis=1) * 1e3      # the row's mean, recomputed
    assert np.mean(err) == pytest.approx(rows[0]['mean_error_mm'], rel=1e-6)
    # 0.07 m circle at 0.1 m/s: pi * 0.07 / 0.1 = 2.2 s of path at 20 Hz
    assert data[-1, 0] == pytest.approx(np.pi * 0.07 / 0.1, abs=0.06)
    assert evaluate_cli.main(args + ['--sim-set', 'arm.payload=0.2']) == 2
    assert "unknown simulator parameter 'arm.payload'" in capsys.readouterr().err


def test_steps_rows_carry_overshoot_rise_and_settle(tmp_path, capsys):
    a = rbf_artifact(tmp_path / 'a.npz', 0)
    assert evaluate_cli.main(['--model', a, '--trajectory', 'steps', '--step-size', '0.02', '--settle', '0.5',
                              '--set', 'horizon=5', '--out', str(tmp_path / 'o'), '--no-plots']) == 0
    row = json.loads((tmp_path / 'o' / 'results.json').read_text())[0]
    assert row['steps'] == 4 and row['overshoot_max_mm'] >= row['overshoot_mm'] >= 0.0
    assert 'Steps (overshoot' in capsys.readouterr().out


def test_the_error_is_each_samples_distance_to_the_reference_at_its_stamp(tmp_path):
    """Checked against an independent calculation: the same simulator replayed with the run's
    commands, its tracker samples over the path, the reference interpolated at each stamp."""
    from chordata_sim.simulator import Simulator
    from dkmpc_controller.closed_loop_in_process import run_in_process
    from dkmpc_controller.mpc import MPCConfig
    from dkmpc_model.models.koopman_model import load_model
    model = load_model(rbf_artifact(tmp_path / 'a.npz', 0))
    t_path = np.array([0.0, 1.0, 2.0])
    xyz = np.array([[0.0, 0.01, 0.4485], [0.01, 0.0, 0.4485], [0.0, -0.01, 0.448]])
    settle = 0.5
    res = run_in_process(model, (t_path, xyz), MPCConfig(horizon=5), seed=2, settle_s=settle)
    sim = Simulator(seed=2)
    samples = []
    for u in res.u:                                   # a command per tracker period, at once
        sim.command(u)
        samples += sim.advance(sim.tracker_period)
    stamps = np.array([s.stamp for s in samples]) - settle
    pos = np.array([s.position for s in samples])
    keep = (stamps >= 0.0) & (stamps <= t_path[-1])
    ref = np.stack([np.interp(stamps[keep], t_path, xyz[:, k]) for k in range(3)], axis=1)
    err_mm = np.linalg.norm(pos[keep] - ref, axis=1) * 1e3
    np.testing.assert_allclose(res.t, stamps[keep], atol=1e-12)
    met = res.metrics()
    assert met['samples'] == keep.sum() >= 30
    assert met['mean_error_mm'] == pytest.approx(err_mm.mean(), rel=1e-12)
    assert met['rmse_mm'] == pytest.approx(np.sqrt(np.mean(err_mm ** 2)), rel=1e-12)
    assert met['max_error_mm'] == pytest.approx(err_mm.max(), rel=1e-12)
    assert met['p95_error_mm'] == pytest.approx(np.percentile(err_mm, 95), rel=1e-12)


def test_every_plant_change_builds_its_simulator():
    """The built-in plant changes (evaluate --plant-changes): each a valid SimConfig that differs from its
    base in exactly its own parameters, by the documented amounts; "+25 %" is relative to the base."""
    from chordata_sim.config import SimConfig
    from dkmpc_controller import plant_changes
    expect = {'nominal': {},
              'payload': {('arm', 'payload_kg'): 0.2},
              'stiffness': {('arm', 'bending_stiffness_nm_per_rad'): [5.0, 3.0, 1.625]},
              'damping': {('arm', 'damping_ratio'): 0.075},
              'valves': {('pneumatics', 'tau_fill_s'): 0.18, ('pneumatics', 'tau_vent_s'): 0.24},
              'latency': {('tracker', 'latency_s'): 0.08, ('pneumatics', 'dead_time_s'): 0.04},
              'tip_offset': {('tracker', 'bias_m'): [0.003, 0.0, 0.0]},
              'stalls': {('tracker', 'stall_rate'): 0.3, ('tracker', 'stall_max_frames'): 4}}
    assert [c.name for c in plant_changes.PLANT_CHANGES] == list(expect)
    base = SimConfig().to_dict()
    for change in plant_changes.PLANT_CHANGES:
        got = change.config(SimConfig()).to_dict()
        diff = {(s, k): got[s][k] for s in got for k in got[s] if got[s][k] != base[s][k]}
        assert diff == expect[change.name], change.name
    heavy = SimConfig().with_overrides({'arm.bending_stiffness_nm_per_rad': [2.0, 2.0, 2.0]})
    assert plant_changes.BY_NAME['stiffness'].config(heavy).arm.bending_stiffness_nm_per_rad == [2.5, 2.5, 2.5]
    assert [c.name for c in plant_changes.select('valves,payload')] == ['nominal', 'valves', 'payload']
    with pytest.raises(ValueError, match='unknown plant change.*known: all, nominal, payload'):
        plant_changes.select('paylod')


def test_plant_changes_run_each_changed_plant_and_compare_to_nominal(tmp_path, capsys):
    a = rbf_artifact(tmp_path / 'a.npz', 0)
    csv = tmp_path / 'short.csv'
    csv.write_text('t,x,y,z\n0,0,0.01,0.4485\n2,0.01,0.0,0.4485\n')
    args = ['--model', a, '--plant-changes', '--trajectory', str(csv), '--settle', '0.5', '--set', 'horizon=5',
            '--no-plots', '--out', str(tmp_path / 'o')]
    assert evaluate_cli.main(args) == 0
    out = capsys.readouterr().out
    assert 'Plant changes' in out and 'latency 80 ms + dead time 40 ms' in out
    rows = json.loads((tmp_path / 'o' / 'results.json').read_text())
    from dkmpc_controller.plant_changes import PLANT_CHANGES
    assert [r['plant_change'] for r in rows] == [c.name for c in PLANT_CHANGES]
    assert rows[0]['ratio_mean_error'] == 1.0 and rows[0]['plant_overrides'] == {}
    nominal = rows[0]['mean_error_mm']
    for r in rows[1:]:                           # every change was applied: another plant, another run
        assert r['plant_overrides'] and r['mean_error_mm'] != nominal, r['plant_change']
        assert r['ratio_mean_error'] == pytest.approx(r['mean_error_mm'] / nominal)
    assert rows[-2]['plant_overrides'] == {'tracker.bias_m': [0.003, 0.0, 0.0]}
    assert rows[-1]['plant_overrides'] == {'tracker.stall_rate': 0.3, 'tracker.stall_max_frames': 4}
    assert (tmp_path / 'o' / 'plant_changes.md').read_text().count('| K-MPC |') == len(PLANT_CHANGES)
    assert (tmp_path / 'o' / 'tip_offset' / 'series' / 'K-MPC_short.csv').exists()
    # the same seed gives the same table (in-process, no wall clock)
    assert evaluate_cli.main(args[:-1] + [str(tmp_path / 'again')]) == 0
    again = json.loads((tmp_path / 'again' / 'results.json').read_text())
    assert [r['mean_error_mm'] for r in again] == [r['mean_error_mm'] for r in rows]
    assert evaluate_cli.main(['--model', a, '--plant-changes', 'nope']) == 2
    assert 'unknown plant change' in capsys.readouterr().err
    assert evaluate_cli.main(['--model', a, '--plant-changes', '--graph']) == 2
    assert evaluate_cli.main(['--model', a, '--real-time-factor', '4']) == 2          # in-process has no clock
    assert evaluate_cli.main(['--model', a, '--plant-changes', '--speed', '0.1']) == 2


def test_a_run_whose_tip_went_non_finite_is_logged_as_diverged_not_a_traceback():
    from dkmpc_controller.evaluate_cli import mean_text
    assert mean_text(1.234) == '1.23 mm'
    assert 'diverged' in mean_text(None)       # row_for turns a NaN mean into None
