"""Training on simulator data (small and fast), scoring, and the train / score executables."""
import json
import subprocess
import sys

import numpy as np
import pytest

from chordata_sim.simulator import Simulator
from dkmpc_common import topics
from dkmpc_model.data.dataset import Segment, Trajectories
from dkmpc_model.data.splits import split_blocks
from dkmpc_model.models.koopman_model import KoopmanModel, load_model
from dkmpc_model.models.losses import LossWeights
from dkmpc_model.models.network import NetConfig
from dkmpc_model.training.deep import TrainConfig, train_deep
from dkmpc_model.training.pipeline import fit
from dkmpc_model.training.rbf import RBFConfig
from dkmpc_model.training.scoring import ScoringError, score, windows


def sim_run(n, seed=0, hold=(0.3, 1.5)):
    """n tuples from the simulator in process: random pressure levels held for random times,
    one command per tracker frame (stamped at the frame), segments cut at dropouts."""
    sim = Simulator(seed=seed)
    rng = np.random.default_rng(seed)
    dt = sim.tracker_period
    level, until = np.zeros(9), np.zeros(9)
    cmds, samples = [], []
    while len(samples) < n + 1:
        due = until <= sim.t + 1e-9
        level[due] = rng.uniform(0, 40, size=due.sum())
        until[due] = sim.t + rng.uniform(*hold, size=due.sum())
        cmds.append((sim.t, sim.command(level)))
        samples += sim.advance(dt)
    return cmds, samples[:n + 1]


def sim_trajectories(n, seed=0):
    cmds, samples = sim_run(n, seed)
    ct = np.array([c[0] for c in cmds])
    cu = np.array([c[1] for c in cmds])
    segs, cur = [], [samples[0]]
    for s in samples[1:]:
        if s.stamp - cur[-1].stamp > 1.5 * 0.05:
            segs.append(cur)
            cur = []
        cur.append(s)
    segs.append(cur)
    out = []
    for seg in segs:
        if len(seg) < 2:
            continue
        t = np.array([s.stamp for s in seg])
        idx = np.searchsorted(ct, t[1:] - 1e-9) - 1       # last command stamped before t_{k+1}
        out.append(Segment(np.array([s.position for s in seg]), cu[idx], t, 'sim'))
    return Trajectories(out, 3, 9, 0.05)


@pytest.fixture(scope='module')
def sim_splits():
    return split_blocks(sim_trajectories(6000, seed=1), fractions=(0.7, 0.15, 0.15), seed=0,
                        n_blocks=10)


def test_scoring_windows_and_persistence_on_hand_made_segments():
    x = np.arange(12, dtype=float).reshape(4, 3) * 1e-3           # moves (3, 3, 3) mm per step
    seg = Segment(x, np.zeros((3, 9)), np.arange(4) * 0.05, 'hand')
    X0, U, Xt = windows([seg], 2)
    assert X0.shape == (2, 3) and U.shape == (2, 2, 9) and Xt.shape == (2, 2, 3)
    assert np.allclose(Xt[1, 1], x[3])
    # z = x_n, A = I, B = 0: the persistence predictor as a model
    persist = KoopmanModel.rbf(np.zeros((0, 3)), 1.0, np.eye(3), np.zeros((3, 9)), np.eye(3),
                               (np.zeros(3), np.full(3, 0.02)), (np.zeros(9), np.full(9, 40.0)))
    r = score(persist, [seg], steps=2)
    assert r['samples'] == 2 and r['steps'] == 2
    assert r['one_step_rmse_mm'] == pytest.approx(np.sqrt(27))     # |(3, 3, 3)| mm
    assert r['n_step_rmse_mm'] == pytest.approx(2 * np.sqrt(27))
    assert r['n_step_mean_mm'] == pytest.approx(2 * np.sqrt(27))
    assert r['persistence_one_step_rmse_mm'] == pytest.approx(r['one_step_rmse_mm'])
    with pytest.raises(ScoringError, match='longer than 5 steps'):
        score(persist, [seg], steps=5)


@pytest.mark.slow
def test_short_training_lowers_the_loss_and_beats_persistence(sim_splits, tmp_path):
    train, val, test = sim_splits
    scalers = train.fit_scalers()
    cfg = TrainConfig(epochs=4, m=5, batch_size=64, patience=10, threads=1, seed=0,
                      weights=LossWeights(), net=NetConfig(encoder_widths=(64, 64),
                                                           decoder_widths=(64, 64)))
    res = train_deep(train, val, scalers, cfg, progress=False,
                     log=lambda s: None)
    hist = res.history
    assert hist[-1]['train_total'] < 0.5 * hist[0]['train_total']
    assert min(h['val_score'] for h in hist) < hist[0]['val_score']
    assert res.best_epoch == min(hist, key=lambda h: h['val_score'])['epoch']
    model = res.net.to_model(*scalers)
    r = score(model, test, steps=10)
    assert r['one_step_rmse_mm'] < r['persistence_one_step_rmse_mm']
    assert r['n_step_rmse_mm'] < 0.6 * r['persistence_n_step_rmse_mm']
    assert np.isfinite(r['rmse_by_step_mm']).all()


@pytest.mark.slow
def test_rbf_fit_on_simulator_data_beats_persistence(sim_splits):
    train, val, test = sim_splits
    model, info, _ = fit('rbf', train, val, RBFConfig(n_centers=50), log=lambda s: None)
    assert info['stable']
    r = score(model, test, steps=10)
    assert r['n_step_rmse_mm'] < 0.6 * r['persistence_n_step_rmse_mm']


def write_sim_bag(path, n, seed):
    from dkmpc_common import conversions as cv
    from dkmpc_model.data import message_fields as mf
    from dkmpc_model.data.bag_io import BagWriter, typestore
    BAG = typestore().types
    cmds, samples = sim_run(n, seed)
    with BagWriter(path, 'mcap') as w:
        for t, u in cmds:
            ns = int(round(t * 1e9))
            w.write(topics.resolved(topics.PRESSURE_CMD), mf.COMMAND_TYPE, cv.pressure_command(u, ns, types=BAG), ns)
        for s in samples:
            ns = int(round(s.stamp * 1e9))
            w.write(topics.resolved(topics.TIP), mf.TIP_TYPE, cv.point_stamped(s.position, ns, 'chordata_base', types=BAG),
                    int(round(s.available * 1e9)))
    return path


def run_exe(exe, *args):
    code = f'import sys; from dkmpc_model.{exe} import main; sys.exit(main({list(map(str, args))!r}))'
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=240)


@pytest.mark.slow
def test_train_and_score_executables_on_bags(tmp_path):
    bag = write_sim_bag(tmp_path / 'train_bag', 1500, seed=2)
    other = write_sim_bag(tmp_path / 'other_bag', 400, seed=3)
    out = tmp_path / 'models' / 'deep.npz'
    r = run_exe('train_cli', bag, '--kind', 'deep', '--out', out, '--epochs', '2', '--m', '4',
                '--widths', '32', '32', '--threads', '1', '--blocks', '10', '--no-progress',
                '--json', tmp_path / 'report.json')
    assert r.returncode == 0, r.stderr + r.stdout
    assert 'test split' in r.stdout and 'persistence' in r.stdout
    model = load_model(out)
    assert out.with_suffix('.png').stat().st_size > 1000                # the training curve
    meta = model.metadata
    assert meta['bags'] == [str(bag)] and len(meta['bags_hash']) == 64
    assert meta['options']['epochs'] == 2 and meta['options']['m'] == 4
    assert meta['net']['encoder_widths'] == [32, 32]
    assert meta['metrics']['steps'] == 10 and meta['metrics']['samples'] > 0
    assert model.tip_readout()[0].shape == (3, model.n_z) and 'tip readout' in r.stdout
    assert meta['readout']['fit_states'] > 1000 and max(meta['readout']['rmse_m']) < 0.05
    # the observer's process noise: the one-step latent residuals' covariance on the training tuples
    W = model.residual_cov()
    assert W.shape == (model.n_z, model.n_z) and np.allclose(W, W.T) and np.all(np.linalg.eigvalsh(W) > -1e-12)
    assert meta['residuals']['tuples'] > 1000 and np.isclose(meta['residuals']['trace'], np.trace(W))
    assert json.loads((tmp_path / 'report.json').read_text())['model_id'] == model.model_id

    js = tmp_path / 'score.json'
    r = run_exe('score_cli', '--model', out, other, '--steps', '5', '--json', js)
    assert r.returncode == 0, r.stderr + r.stdout
    s = json.loads(js.read_text())
    for key in ('samples', 'steps', 'one_step_rmse_mm', 'n_step_rmse_mm', 'n_step_mean_mm',
                'persistence_one_step_rmse_mm', 'persistence_n_step_rmse_mm'):
        assert key in s, key
    assert s['steps'] == 5 and s['model_id'] == model.model_id and s['samples'] > 300
    assert '5-step RMSE' in r.stdout

    rbf = tmp_path / 'rbf.npz'
    r = run_exe('train_cli', bag, '--kind', 'rbf', '--out', rbf, '--centers', '30', '--blocks', '10',
                '--history', '1', '--input-history', '0')
    assert r.returncode == 0, r.stderr + r.stdout
    hist = load_model(rbf)
    assert hist.kind == 'rbf' and (hist.history, hist.n_tip, hist.n_x) == (1, 3, 6)
    r = run_exe('score_cli', '--model', rbf, other, '--json', js)       # plain bags: stacked
    assert r.returncode == 0, r.stderr + r.stdout
    h = json.loads(js.read_text())
    assert h['one_step_rmse_mm'] < h['persistence_one_step_rmse_mm']

    r = run_exe('score_cli', '--model', tmp_path / 'missing.npz', other)
    assert r.returncode == 2 and 'missing' in r.stderr
    r = run_exe('train_cli', tmp_path / 'no_bag', '--out', tmp_path / 'x.npz')
    assert r.returncode == 2 and 'no_bag' in r.stderr


@pytest.mark.slow
def test_time_limit_and_early_stopping_end_training(sim_splits):
    train, val, _ = sim_splits
    scalers = train.fit_scalers()
    small = NetConfig(encoder_widths=(16,), decoder_widths=(16,))
    res = train_deep(train, val, scalers,
                     TrainConfig(epochs=5, m=3, time_limit_s=1e-9, threads=1, net=small),
                     progress=False, log=lambda s: None)
    assert len(res.history) == 1 and 'time limit' in res.stopped and "machine's speed" in res.stopped
    res = train_deep(train, val, scalers,
                     TrainConfig.paper(epochs=50, m=3, patience=1, min_rel_improvement=0.5, threads=1,
                                       net=small), progress=False, log=lambda s: None)
    assert len(res.history) == 2 and 'early stop' in res.stopped and res.best_epoch <= 2


@pytest.mark.slow
def test_the_default_schedule_anneals_over_its_updates_and_no_clock_stops_it(sim_splits, monkeypatch):
    """cosine: as many epochs as the update budget takes, the rate from lr down to lr * lr_final along
    a half cosine, every update; validation never stops it early; past warn_after_s the log says so
    once and training goes on; time_limit_s 0 is no limit."""
    import math

    import torch
    train, val, _ = sim_splits
    small = NetConfig(encoder_widths=(8,), decoder_widths=(8,))
    rates = []
    step = torch.optim.Adam.step

    def spy(self, *a, **kw):
        rates.append(self.param_groups[0]['lr'])
        return step(self, *a, **kw)
    monkeypatch.setattr(torch.optim.Adam, 'step', spy)
    logs = []
    cfg = TrainConfig(updates=25, batch_size=256, m=2, threads=1, net=small, patience=1, warn_after_s=1e-9)
    res = train_deep(train, val, train.fit_scalers(), cfg, progress=False, log=logs.append)
    n_batches = math.ceil(len(train.windows(2)[0]) / 256)
    epochs = math.ceil(25 / n_batches)
    assert len(res.history) == epochs > 1 and len(rates) == epochs * n_batches
    T = len(rates)
    assert rates == pytest.approx([5e-3 * (0.01 + 0.99 * 0.5 * (1 + math.cos(math.pi * k / T))) for k in range(T)])
    assert rates[0] == 5e-3 and rates[-1] < 5e-3 * 0.02                    # down to about lr * lr_final
    assert 'schedule complete' in res.stopped
    assert sum('past the' in line for line in logs) == 1
    assert TrainConfig().time_limit_s == 0 and TrainConfig().schedule == 'cosine'


@pytest.mark.slow
def test_lr_halves_without_progress_and_the_best_epochs_weights_are_returned(sim_splits, monkeypatch):
    """Scripted validation scores: epoch 3 is the best but improves by less than 0.1 %, so from
    epoch 3 on there is no progress: the rate halves after epoch 5 (3 epochs), training stops after
    epoch 8 (6 epochs), and the weights returned are epoch 3's, not the last."""
    import torch

    from dkmpc_model.training import deep
    scores = iter([5.0, 3.0, 2.9985] + [3.5] * 20)
    snapshots = []

    def scripted(net, *args, **kw):
        snapshots.append({k: v.clone() for k, v in net.state_dict().items()})
        return dict.fromkeys(deep.TERMS, 0.0) | {'total': next(scores)}
    monkeypatch.setattr(deep, 'evaluate', scripted)
    train, val, _ = sim_splits
    small = NetConfig(encoder_widths=(8,), decoder_widths=(8,))
    res = train_deep(train, val, train.fit_scalers(),
                     TrainConfig.paper(epochs=50, m=2, threads=1, net=small), progress=False, log=lambda s: None)
    assert [h['lr'] for h in res.history] == [1e-3] * 5 + [5e-4] * 3
    assert res.best_epoch == 3 and 'early stop' in res.stopped and len(res.history) == 8
    final = res.net.state_dict()
    assert all(torch.equal(final[k], snapshots[2][k]) for k in final)
    assert not all(torch.equal(final[k], snapshots[-1][k]) for k in final)


@pytest.mark.slow
def test_training_is_deterministic_for_a_seed(sim_splits):
    """Every figure in the READMEs relies on it: same data and seed, the same weights, bit for bit."""
    import torch
    train, val, _ = sim_splits
    small = NetConfig(encoder_widths=(8,), decoder_widths=(8,))

    def weights(seed):
        res = train_deep(train, val, train.fit_scalers(), TrainConfig(epochs=2, m=2, threads=1, net=small,
                                                                      seed=seed),
                         progress=False, log=lambda s: None)
        return res.net.state_dict(), [h['val_score'] for h in res.history]
    (a, ha), (b, hb), (c, _) = weights(0), weights(0), weights(1)
    assert ha == hb and all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


@pytest.fixture(scope='module')
def collected_bag(tmp_path_factory):
    """A small collect_sim bag: tip, pressure commands and pressure states, as a live recording."""
    from dkmpc_model.data.collect_sim import collect
    bag = tmp_path_factory.mktemp('collected') / 'bag'
    collect(bag, 300, seed=4, progress=False)
    return bag


def one_line_error(capsys):
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1, err
    return err[0]


def test_train_and_score_refuse_a_command_topic_of_another_type(collected_bag, tmp_path, capsys):
    from dkmpc_model import score_cli, train_cli
    out = tmp_path / 'state.npz'
    rbf = ['--kind', 'rbf', '--centers', '20', '--no-progress']
    # the newcomer's mistake: PressureState holds measured pressures and setpoints (n_u = 18)
    assert train_cli.main([str(collected_bag), '--out', str(out), '--command-topic',
                           topics.resolved(topics.PRESSURE_STATE), *rbf]) == 2
    err = one_line_error(capsys)
    for words in (str(collected_bag), "'/chordata/pressure_state'", 'dkmpc_msgs/msg/PressureState',
                  'not dkmpc_msgs/msg/PressureCommand', 'setpoints_kpa[9]: 18 values', '--command-fields'):
        assert words in err, err
    assert not out.exists()
    # naming the fields is the way to train on another type
    assert train_cli.main([str(collected_bag), '--out', str(out), '--command-topic',
                           topics.resolved(topics.PRESSURE_STATE), '--command-fields', 'setpoints_kpa', *rbf]) == 0
    assert load_model(out).n_u == 9
    capsys.readouterr()
    assert score_cli.main(['--model', str(out), str(collected_bag), '--command-topic',
                           topics.resolved(topics.PRESSURE_STATE)]) == 2
    assert '--command-fields' in one_line_error(capsys)
    assert score_cli.main(['--model', str(out), str(collected_bag), '--command-topic',
                           topics.resolved(topics.PRESSURE_STATE), '--command-fields', 'setpoints_kpa']) == 0


def test_an_option_of_the_other_kind_is_refused_not_ignored(collected_bag, tmp_path, capsys):
    from dkmpc_model import train_cli
    out = tmp_path / 'm.npz'
    # the newcomer's mistake: --epochs means nothing to the RBF fit
    assert train_cli.main([str(collected_bag), '--out', str(out), '--kind', 'rbf', '--centers', '20',
                           '--epochs', '3']) == 2
    err = one_line_error(capsys)
    assert '--epochs applies to --kind deep only' in err and 'this is --kind rbf' in err, err
    assert not out.exists()
    assert train_cli.main([str(collected_bag), '--out', str(out), '--kind', 'rbf', '--lr', '0.1',
                           '--paper-loss']) == 2
    assert '--lr, --paper-loss apply to --kind deep only' in one_line_error(capsys)
    # and the other way round (deep is the default kind); refused before any bag is read
    assert train_cli.main([str(tmp_path / 'no_bag'), '--out', str(out), '--ridge', '1e-3']) == 2
    assert '--ridge applies to --kind rbf only' in one_line_error(capsys)
    # options of both kinds, and the defaults, are fine
    assert train_cli.main([str(collected_bag), '--out', str(out), '--kind', 'rbf', '--centers', '20',
                           '--seed', '3', '--no-progress']) == 0 and out.exists()
    assert 'default 60' in train_cli.build_parser().format_help()        # --help keeps the defaults


def test_train_options_choose_the_schedule_and_the_papers_hyperparameters_are_one_flag_away():
    from dkmpc_model.train_cli import build_parser, deep_config

    def cfg(*opts):
        return deep_config(build_parser().parse_args(['bag', '--out', 'm.npz', *opts]))
    default = cfg()
    assert (default.schedule, default.lr, default.batch_size, default.updates, default.epochs) == ('cosine', 5e-3, 64, 9000, None)
    assert default.time_limit_s == 0
    paper = cfg('--paper-hyperparameters')
    assert (paper.schedule, paper.lr, paper.batch_size, paper.patience) == ('plateau', 1e-3, 64, 6)
    assert cfg('--paper-hyperparameters', '--lr', '2e-3').lr == 2e-3          # a given option still wins
    assert cfg('--epochs', '5').epochs == 5 and cfg('--updates', '100').updates == 100
    assert default.reconstruct == 'state' and cfg('--reconstruct', 'tips').reconstruct == 'tips'


def test_training_flushes_denormals_inside_and_leaves_the_callers_setting(sim_splits):
    """Denormals are flushed while the net trains (4x faster epochs late in a training) and the CPU flag,
    global to the thread, is the caller's again after: left set, it broke hypothesis in a later test."""
    import torch

    from dkmpc_model.training import deep
    train, val, _ = sim_splits
    small = NetConfig(encoder_widths=(8,), decoder_widths=(8,))
    seen = []
    for before in (False, True):
        torch.set_flush_denormal(before)
        try:
            train_deep(train, val, train.fit_scalers(), TrainConfig(epochs=1, m=2, threads=1, net=small),
                       progress=False, log=lambda s: seen.append(deep.flushing_denormals()))
            assert deep.flushing_denormals() is before
        finally:
            torch.set_flush_denormal(False)
    assert seen and all(seen)          # each epoch's log line was written with denormals flushed


def test_reconstructing_the_tips_trains_through_fit_on_a_state_with_past_inputs(sim_splits):
    """fit hands train_deep the state's tip width: with --reconstruct tips the validation recon term is
    over the tips (now and D earlier) alone, so it is smaller than the same net's term over the state."""
    from dkmpc_model.models.state import with_state
    from dkmpc_model.training.deep import reconstructed_features
    from dkmpc_model.training.pipeline import StateChoice
    train, val, _ = (with_state(s, 1, 2) for s in sim_splits)
    small = NetConfig(n_z=6, encoder_widths=(16,), decoder_widths=(16,))
    runs = {}
    for rec in ('state', 'tips'):
        model, info, history = fit('deep', train, val, TrainConfig(epochs=1, m=2, threads=1, net=small, reconstruct=rec),
                                   state=StateChoice(1, 2, None), progress=False, log=lambda *a: None)
        runs[rec] = history[-1]
        assert info['config']['reconstruct'] == rec
    assert reconstructed_features('tips', 6, train.n_x) == 6 and train.n_x == 6 + 18
    assert runs['tips']['val_recon'] < runs['state']['val_recon']
    with pytest.raises(ValueError, match='tip width'):
        train_deep(train, val, train.fit_scalers(), TrainConfig(epochs=1, m=2, threads=1, net=small, reconstruct='tips'))
