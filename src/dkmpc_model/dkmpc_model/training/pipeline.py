"""From bags to a model file: what `train` does, as one function of plain arguments (its command line,
argparse and all, is train_cli.py).

    report = train_model(['bags/run1'], 'runs/dk.npz', 'deep', TrainConfig(), state=DEFAULT_STATE)

The bags are loaded and aligned (data.loading.load_bags), turned into model states (models.state.with_state),
split into train / validation / test blocks (data.splits.split_blocks, seeded) and normalised with scalers
fitted on the training split; the model is fitted (deep: deep.train_deep with the validation split; rbf:
rbf.py's EDMDc on the training tuples), given the steps after a fit (a stable A, the deep model's tip
readout, the residual covariance) and built once, scored on the test split (scoring.score) and written
(model_file.py) with the options, bag names and hash, split sizes, metrics and, for the deep model, a
training-curve PNG beside it.
"""
import datetime
import hashlib
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dkmpc_common import cpu_kernels, topics
from dkmpc_model.data import alignment
from dkmpc_model.models.koopman_model import KoopmanModel
from dkmpc_model.models.liftings import LIFTINGS
from dkmpc_model.models.readout import tip_readout
from dkmpc_model.models.residuals import residual_cov
from dkmpc_model.models.stability import project_stable

from .device import resolve_device
from .scoring import format_table, score


@dataclass(frozen=True)
class StateChoice:
    """The state a model is trained on (models/state.py): the tip now, `history` earlier tips, the
    measured pressures of `pressure_topic` (None: none) and `input_history` previous inputs."""
    history: int = 0
    input_history: int = 0
    pressure_topic: str | None = None

    @property
    def plain(self):
        """The paper's state: the tip alone."""
        return not (self.history or self.input_history or self.pressure_topic)


# The default state, chosen by measurement in closed loop (./dkmpc bench dynamics; docs/results.md, "The
# state"): the tip now and 2 earlier samples with the 2 previous inputs, latent 32, tracks as well as or
# better than the same with measured pressures, and needs no pressure sensors.
DEFAULT_STATE = StateChoice(history=2, input_history=2)
PAPER_STATE = StateChoice()
PAPER_LATENT = 12           # the paper's Table II
DEFAULT_LATENT = 32         # with the default state's 27 coordinates


def default_latent(state):
    """The deep model's latent size for a state: the paper's for the paper's state."""
    return PAPER_LATENT if state.plain else DEFAULT_LATENT


def bags_hash(paths):
    """sha256 over the files of the bags (names relative to each bag, and bytes), in order."""
    h = hashlib.sha256()
    for p in map(Path, paths):
        files = [p] if p.is_file() else sorted(f for f in p.rglob('*') if f.is_file())
        for f in files:
            h.update(str(f.relative_to(p) if f != p else f.name).encode())
            with open(f, 'rb') as fh:
                for block in iter(lambda: fh.read(1 << 20), b''):
                    h.update(block)
    return h.hexdigest()


def fit(kind, train, val, config=None, state=PAPER_STATE, device='cpu', progress=True, log=print):
    """Fit a model of `kind` on the splits (which hold the states of `state`: models.state.with_state) and
    build it once, with the steps after the fit; returns (KoopmanModel, info dict, the deep training's
    per-epoch history or None).  config: a deep.TrainConfig or an rbf.RBFConfig (None: the defaults)."""
    x_scaler, u_scaler = train.fit_scalers()
    X, U, Xn = train.tuples()
    D, K = state.history, state.input_history
    n_p = int(getattr(train, 'n_pressure', 0) or 0)
    meta = {'history': D, 'input_history': K, 'n_pressure': n_p, 'n_tip': (train.n_x - n_p - K * train.n_u) // (D + 1)}
    if n_p:
        meta.update(pressure_topic=state.pressure_topic or train.pressure_topic,
                    pressure_pairing=alignment.PRESSURE_PAIRING)
    t0 = time.monotonic()
    history = None
    if kind == 'deep':
        from . import deep
        cfg = config or deep.TrainConfig()
        dev = resolve_device(device)
        result = deep.train_deep(train, val, (x_scaler, u_scaler), cfg, progress, log, device=dev,
                                 tip_width=(D + 1) * meta['n_tip'])
        history = result.history
        info = {'seconds': result.seconds, 'best_epoch': result.best_epoch, 'stopped': result.stopped, 'device': dev,
                'cpu_kernels': cpu_kernels.torch_in_effect(),
                'epochs_run': len(history), 'config': cfg.to_dict(),
                'history': [{k: h[k] for k in ('epoch', 'time_s', 'train_total', 'val_score')} for h in history]}
        arrays, meta = result.net.file_entries(x_scaler, u_scaler, meta)
        # A learnt freely can end slightly unstable: project it onto spectral radius <= 1 (stability.py)
        arrays['A'], meta['stability'] = project_stable(arrays['A'])
        st = meta['stability']
        info['spectral_radius'] = st['spectral_radius']
        log(f"deep Koopman: spectral radius of A {st['spectral_radius']:.5f}"
            + (f" (trained {st['spectral_radius_trained']:.5f}; {st['method']})" if st['projected'] else ''))
    elif kind == 'rbf':
        from .rbf import RBFConfig, fit_rbf_entries
        cfg = config or RBFConfig()
        arrays, meta = fit_rbf_entries(X, U, Xn, x_scaler, u_scaler, cfg, meta)
        info = {'seconds': time.monotonic() - t0, 'config': cfg.to_dict(), **meta['fit']}
        log(f"RBF EDMDc: {cfg.n_centers} centres ({cfg.centers}), width {cfg.width}, ridge "
            f"{info['ridge_used']:g}, spectral radius of A {info['spectral_radius']:.5f}"
            f"{'' if info['stable'] else ' (UNSTABLE: above the limit after every ridge tried)'}")
    else:
        raise ValueError(f"unknown kind {kind!r} (use 'deep' or 'rbf')")
    # The steps below encode with the lifting the model will have (the same arithmetic as the model's).
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in arrays.items()}
    encode = LIFTINGS[kind](arrays, meta, train.n_x, arrays['A'].shape[0]).encode
    if kind == 'deep':          # the RBF lift holds x_n itself: its readout is exact (C), none to fit
        arrays['readout'], meta['readout'] = tip_readout(encode, x_scaler, X, meta['n_tip'])
        info['readout'] = meta['readout']
        log('tip readout (linear, for the MPC\'s cost: tip): RMSE on the training states '
            + ' / '.join(f'{1e3 * v:.2f}' for v in info['readout']['rmse_m']) + ' mm per axis')
    arrays['residual_cov'], meta['residuals'] = residual_cov(encode, x_scaler, u_scaler, arrays['A'], arrays['B'],
                                                             X, U, Xn)
    info['residuals'] = meta['residuals']
    log(f"one-step latent residuals (the observer's process noise): trace {info['residuals']['trace']:.3g}")
    return KoopmanModel(kind, arrays, meta), info, history


def train_model(bags, out, kind='deep', config=None, *, state=DEFAULT_STATE,
                tip_topic=topics.resolved(topics.TIP), command_topic=topics.resolved(topics.PRESSURE_CMD),
                tip_fields=None, command_fields=None, fractions=(0.7, 0.15, 0.15), blocks=20, seed=0, steps=10,
                device='cpu', options=None, progress=True, log=print):
    """Everything `train` does: the model of `kind` fitted on `bags`, written to `out`; returns the report.

    config: deep.TrainConfig or rbf.RBFConfig (None: the defaults); state: a StateChoice; the topics and
    fields: data.loading.load_bags's (a topic of another type than the standard one needs named fields);
    fractions, blocks, seed: the split (data.splits.split_blocks); steps: N of the N-step test error;
    device: 'auto' | 'cpu' | 'cuda' (device.py; deep only); options: what the file records as the options
    (default: these arguments).  DatasetError, ValueError or OSError say what is wrong with the input.
    """
    from dkmpc_model.data.loading import STANDARD_TYPES, load_bags
    from dkmpc_model.data.splits import split_blocks
    trajs = load_bags(bags, tip_topic=tip_topic, command_topic=command_topic, tip_fields=tip_fields,
                      command_fields=command_fields, expect_types=STANDARD_TYPES, pressure_topic=state.pressure_topic)
    log(trajs.summary())
    if not state.plain:
        from dkmpc_model.models.state import with_state
        trajs = with_state(trajs, state.history, state.input_history)
        log(f'state: tip + {state.history} past tips'
            + (f' + {trajs.n_pressure} pressures ({state.pressure_topic})' if state.pressure_topic else '')
            + f' + {state.input_history} past inputs: n_x = {trajs.n_x}, {trajs.n_tuples} tuples')
    train, val, test = split_blocks(trajs, fractions=fractions, seed=seed, n_blocks=blocks)
    log(f'split: train {train.n_tuples}, validation {val.n_tuples}, test {test.n_tuples} tuples')
    model, info, history = fit(kind, train, val, config, state, device, progress, log)
    metrics = score(model, test, steps=steps)
    if options is None:
        options = dict(kind=kind, out=str(out), history=state.history, input_history=state.input_history,
                       pressure_topic=state.pressure_topic, tip_topic=tip_topic, command_topic=command_topic,
                       tip_fields=tip_fields, command_fields=command_fields, fractions=list(fractions),
                       blocks=blocks, seed=seed, steps=steps)
    model.metadata.update(
        options=options, bags=[str(b) for b in bags], bags_hash=bags_hash(bags),
        data_fingerprint=trajs.fingerprint(), dt=trajs.dt, tip_topic=tip_topic, command_topic=command_topic,
        split={'train': train.n_tuples, 'val': val.n_tuples, 'test': test.n_tuples},
        training=info, metrics=metrics, spectral_radius=info['spectral_radius'],
        created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'))
    out = Path(out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True)
    model.save(out)
    curve = None
    if history:
        from .deep import plot_history
        curve = plot_history(history, out.with_suffix('.png'), f'deep Koopman {model.model_id}')
    log(f"\ntrained {model.kind} model {model.model_id} in {info['seconds']:.1f} s"
        + (f" ({info['epochs_run']} epochs, best {info['best_epoch']}; {info['stopped']})"
           if kind == 'deep' else '') + f"; spectral radius of A {info['spectral_radius']:.5f}"
        + (f"; torch's CPU kernels {info['cpu_kernels']}" if info.get('device') == 'cpu' else ''))
    log('test split:\n' + format_table(metrics))
    log(f'model written to {out}' + (f', training curve {curve}' if curve else ''))
    return {'model': str(out), 'model_id': model.model_id, 'kind': model.kind,
            'train_seconds': info['seconds'], 'curve': str(curve) if curve else None,
            'split': model.metadata['split'], 'metrics': metrics,
            'spectral_radius': info['spectral_radius'],
            **({k: info[k] for k in ('epochs_run', 'best_epoch', 'stopped')} if kind == 'deep' else {})}
