"""`train BAG... --kind deep|rbf --out MODEL`: fit a Koopman model on bags, score it, save it.

The bags are loaded and aligned by dkmpc_model.dataset, split into train / validation / test
blocks (split_blocks, seeded), normalised with scalers fitted on the training split, fitted (deep:
train_deep with early stopping on the validation split; rbf: EDMDc on the training tuples),
scored on the test split (scoring.score), and written as one artifact file (artifact.py) with
the options, bag names and hash, split sizes, metrics and a training-curve PNG beside it.
"""
import argparse
import datetime
import hashlib
import json
import sys
import time
from pathlib import Path

from dkmpc_ros import topics

from . import alignment, device
from .dataset import add_topic_options
from .scoring import format_table, score

# The default state, chosen by measurement (docs/results.md, "The state"); without pressures in the bags
# the best state without them.
DEFAULT_PRESSURE_TOPIC = topics.resolved(topics.PRESSURE_STATE)
# Measured (./dkmpc bench dynamics): the tip now and 2 earlier samples with the 2 previous inputs,
# latent 32, tracks as well as or better than the same with measured pressures, and needs no
# pressure sensors.
DEFAULT_STATE = {'history': 2, 'input_history': 2, 'pressure': False}
DEFAULT_STATE_NO_PRESSURE = {'history': 2, 'input_history': 2}
PAPER_LATENT = 12           # the paper's Table II
DEFAULT_LATENT = 32         # with the default state's 27 coordinates


def resolve_state(args, bags_have_topic=None, log=print):
    """Fill args.history / input_history / pressure_topic from the options and the defaults.

    bags_have_topic(topic) -> bool: whether every bag holds the topic (only asked for the default)."""
    if args.paper_state:
        given = [n for n, v in (('--history', args.history), ('--input-history', args.input_history),
                                ('--pressure-topic', args.pressure_topic)) if v not in (None, 0, 'none')]
        if given:
            raise ValueError(f'--paper-state is the tip alone: drop {", ".join(given)}')
        args.history, args.input_history, args.pressure_topic = 0, 0, None
        return args
    explicit = args.pressure_topic is not None
    if explicit:
        args.pressure_topic = None if args.pressure_topic.lower() in ('none', '') else args.pressure_topic
    elif DEFAULT_STATE['pressure']:
        if bags_have_topic is None or bags_have_topic(DEFAULT_PRESSURE_TOPIC):
            args.pressure_topic = DEFAULT_PRESSURE_TOPIC
        else:
            d = DEFAULT_STATE_NO_PRESSURE
            log(f'train: the bags have no {DEFAULT_PRESSURE_TOPIC}: training the best state without measured '
                f'pressures (history {args.history if args.history is not None else d["history"]}, '
                f'input history {args.input_history if args.input_history is not None else d["input_history"]})')
            for k in ('history', 'input_history'):
                if getattr(args, k) is None:
                    setattr(args, k, d[k])
    for k in ('history', 'input_history'):
        if getattr(args, k) is None:
            setattr(args, k, DEFAULT_STATE[k])
        if getattr(args, k) < 0:
            raise ValueError(f'--{k.replace("_", "-")} must be >= 0, got {getattr(args, k)}')
    return args


def bags_have(paths):
    """topic -> whether every bag has it (read from the bags' connections)."""
    def check(topic):
        from rosbags.highlevel import AnyReader
        for p in map(Path, paths):
            p = p.parent if p.is_file() else p
            try:
                with AnyReader([p]) as r:
                    if topic not in {c.topic for c in r.connections}:
                        return False
            except Exception:      # noqa: BLE001 - the loader reports unreadable bags itself
                return True
        return True
    return check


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


def deep_config(args):
    from .koopman_net import NetConfig
    from .losses import LossWeights
    from .train_deep import TrainConfig
    weights = LossWeights(recon=args.lambda_recon, pred=args.lambda_pred, linear=args.lambda_linear,
                          l2=args.lambda_l2, decoded=0.0 if args.paper_loss else args.lambda_decoded)
    latent = args.latent or (PAPER_LATENT if not (args.history or args.input_history or args.pressure_topic)
                             else DEFAULT_LATENT)
    net = NetConfig(n_z=latent, encoder_widths=tuple(args.widths),
                    decoder_widths=tuple(args.decoder_widths or args.widths))
    chosen = dict(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, schedule=args.schedule,
                  updates=args.updates, patience=args.patience)
    base = TrainConfig.paper() if args.paper_hyperparameters else TrainConfig()
    chosen = {k: (getattr(base, k) if v is None else v) for k, v in chosen.items()}
    return TrainConfig(**chosen, m=args.m, seed=args.seed, threads=args.threads, time_limit_s=args.time_limit,
                       decoded_metric=args.decoded_metric, weights=weights, net=net)


def rbf_config(args):
    from .rbf import RBFConfig
    return RBFConfig(n_centers=args.centers, width=args.width, ridge=args.ridge,
                     centers=args.center_method, seed=args.seed)


def stable_deep(model, log=print):
    """The deep model with A projected onto spectral radius <= 1 (stability.project_stable); the
    radius before and after go into the metadata (``stability``) and the report."""
    from .artifact import KoopmanModel
    from .stability import project_stable
    A, info = project_stable(model.A)
    arrays = dict(model.arrays(), A=A)
    meta = dict(model.metadata, stability=info)
    meta.pop('model_id', None)
    out = KoopmanModel('deep', arrays, meta)
    log(f"deep Koopman: spectral radius of A {info['spectral_radius']:.5f}"
        + (f" (trained {info['spectral_radius_trained']:.5f}; {info['method']})" if info['projected'] else ''))
    return out


def with_residuals(model, train, info, log=print):
    """The model with its one-step latent residual covariance on the training tuples (residuals.py)."""
    from .residuals import with_residual_cov
    model, info['residuals'] = with_residual_cov(model, *train.tuples())
    log(f"one-step latent residuals (the observer's process noise): trace {info['residuals']['trace']:.3g}")
    return model


def fit(kind, train, val, args, progress=True, log=print):
    """Fit a model of `kind` on the splits; returns (KoopmanModel, info dict, history or None).

    With args.history D > 0 the splits must hold stacked states (history.with_history)."""
    x_scaler, u_scaler = train.fit_scalers()
    D, K = getattr(args, 'history', 0) or 0, getattr(args, 'input_history', 0) or 0
    n_p = int(getattr(train, 'n_pressure', 0) or 0)
    state = {'history': D, 'input_history': K, 'n_pressure': n_p,
             'n_tip': (train.n_x - n_p - K * train.n_u) // (D + 1)}
    if n_p:
        state.update(pressure_topic=getattr(args, 'pressure_topic', None) or train.pressure_topic,
                     pressure_pairing=alignment.PRESSURE_PAIRING)
    t0 = time.monotonic()
    if kind == 'deep':
        from .train_deep import train_deep
        cfg = deep_config(args)
        dev = device.resolve(getattr(args, 'device', 'cpu'))
        result = train_deep(train, val, (x_scaler, u_scaler), cfg, progress, log, device=dev)
        info = {'seconds': result.seconds, 'best_epoch': result.best_epoch, 'stopped': result.stopped, 'device': dev,
                'epochs_run': len(result.history), 'config': cfg.to_dict(),
                'history': [{k: h[k] for k in ('epoch', 'time_s', 'train_total', 'val_score')}
                            for h in result.history]}
        model = stable_deep(result.net.to_artifact(x_scaler, u_scaler, meta=state), log)
        info['spectral_radius'] = model.metadata['stability']['spectral_radius']
        from .readout import with_readout
        model, info['readout'] = with_readout(model, train.tuples()[0])
        log('tip readout (linear, for the MPC\'s cost: tip): RMSE on the training states '
            + ' / '.join(f'{1e3 * v:.2f}' for v in info['readout']['rmse_m']) + ' mm per axis')
        return with_residuals(model, train, info, log), info, result.history
    if kind == 'rbf':
        from .rbf import fit_rbf
        cfg = rbf_config(args)
        X, U, Xn = train.tuples()
        model = fit_rbf(X, U, Xn, x_scaler, u_scaler, cfg, meta=state)
        info = {'seconds': time.monotonic() - t0, 'config': cfg.to_dict(), **model.metadata['fit']}
        log(f"RBF EDMDc: {cfg.n_centers} centres ({cfg.centers}), width {cfg.width}, ridge "
            f"{info['ridge_used']:g}, spectral radius of A {info['spectral_radius']:.5f}"
            f"{'' if info['stable'] else ' (UNSTABLE: above the limit after every ridge tried)'}")
        return with_residuals(model, train, info, log), info, None
    raise ValueError(f"unknown kind {kind!r} (use 'deep' or 'rbf')")


def build_parser():
    p = argparse.ArgumentParser(
        prog='train', description='Fit a deep Koopman (or RBF Koopman) model on bags; score it on '
        'the held-out test split; write the model file (numpy .npz, see dkmpc_model.artifact).')
    p.add_argument('bags', nargs='+', metavar='BAG', help='rosbag2 folders with tip and command topics')
    p.add_argument('--kind', choices=('deep', 'rbf'), default='deep', help='model kind (default deep)')
    p.add_argument('--out', required=True, metavar='MODEL', help='model file to write (.npz)')
    add_topic_options(p)
    p.add_argument('--seed', type=int, default=0, help='seed of the split, the init and the batches')
    p.add_argument('--steps', type=int, default=10, help='N of the N-step test error (default 10)')
    p.add_argument('--val-fraction', type=float, default=0.15)
    p.add_argument('--test-fraction', type=float, default=0.15)
    p.add_argument('--blocks', type=int, default=20, help='time blocks of the random split (default 20)')
    p.add_argument('--history', type=int, default=None, metavar='D',
                   help=f'state: the tip now and D earlier samples (default {DEFAULT_STATE["history"]}; '
                   '0 with the options below: the paper\'s state, the tip alone); see the README')
    p.add_argument('--input-history', type=int, default=None, metavar='K',
                   help=f'state: also the K previous inputs u_(k-1)..u_(k-K) (default {DEFAULT_STATE["input_history"]})')
    p.add_argument('--pressure-topic', default=None, metavar='TOPIC',
                   help='state: also the measured pressures of this dkmpc_msgs/PressureState topic, paired '
                   'with each tip sample (the last stamped at or before it); "none": no pressures (default: '
                   + (f'{DEFAULT_PRESSURE_TOPIC}, and the best state without pressures, said in one line, '
                      'if the bags have no such topic)' if DEFAULT_STATE['pressure'] else 'none)'))
    p.add_argument('--paper-state', action='store_true',
                   help='the paper\'s state, the tip alone (--history 0 --input-history 0 --pressure-topic none)')
    p.add_argument('--json', metavar='OUT', help='also write the training report as JSON')
    p.add_argument('--no-progress', action='store_true', help='no progress bars')
    d = p.add_argument_group('deep model (defaults: the paper\'s network and loss, Table II, with a measured '
                             'schedule; dkmpc_model README "The deep model")')
    d.add_argument('--schedule', choices=('cosine', 'plateau'), default=None,
                   help='cosine: --updates batch updates, the rate annealed to 1 %% (default); plateau: the rate '
                   'halved after 3 epochs without progress, early stop after --patience (the paper\'s rule)')
    d.add_argument('--updates', type=int, default=None,
                   help='cosine: batch updates in all, whatever the data size (default 9000: 20 epochs of the '
                   'paper-size data)')
    d.add_argument('--epochs', type=int, default=None,
                   help='cosine: the budget in epochs instead of --updates; plateau: the epoch limit (default 60)')
    d.add_argument('--batch-size', type=int, default=None, help='default 64 (Table II)')
    d.add_argument('--lr', type=float, default=None, help='the first learning rate (default 5e-3; 1e-3 with '
                   '--paper-hyperparameters)')
    d.add_argument('--paper-hyperparameters', action='store_true',
                   help='the paper\'s Table II: lr 1e-3, batch 64, with the plateau schedule (up to 60 epochs)')
    d.add_argument('--m', type=int, default=10, help='prediction steps of the m-step losses (default 10)')
    d.add_argument('--latent', type=int, default=None,
                   help=f'latent size n_z (default {DEFAULT_LATENT}; {PAPER_LATENT}, the paper\'s, with the paper\'s state)')
    d.add_argument('--widths', type=int, nargs='+', default=[128, 256], help='encoder hidden widths')
    d.add_argument('--decoder-widths', type=int, nargs='+', help='decoder hidden widths (default: --widths)')
    d.add_argument('--lambda-recon', type=float, default=1.0, help='lambda1, Eq. 7 (default 1)')
    d.add_argument('--lambda-pred', type=float, default=1.0, help='lambda2, Eq. 9 (default 1)')
    d.add_argument('--lambda-linear', type=float, default=1.0, help='lambda3, Eq. 8 (default 1)')
    d.add_argument('--lambda-l2', type=float, default=1e-7, help='lambda4, weight L2 (default 1e-7)')
    d.add_argument('--lambda-decoded', type=float, default=1.0,
                   help='decoded m-step prediction term (default 1; 0 = the paper\'s loss)')
    d.add_argument('--decoded-metric', choices=('normalised', 'physical'), default='normalised',
                   help='units of the decoded term: normalised (per-axis min-max) or physical '
                   '(weighted by the squared axis ranges: the Euclidean tip error)')
    d.add_argument('--paper-loss', action='store_true', help='the paper\'s loss only (lambda-decoded 0)')
    d.add_argument('--patience', type=int, default=None, help='plateau: early-stopping patience, epochs (default 6)')
    d.add_argument('--device', choices=device.CHOICES, default='auto',
                   help='where to train: auto (CUDA when torch sees a GPU, else CPU; default), cpu, or cuda '
                   '(an error without a GPU); the model file is the same kind either way')
    d.add_argument('--threads', type=int, default=1, help='torch CPU threads (default 1: on a shared 2-core machine more threads ran up to 17x slower)')
    d.add_argument('--time-limit', type=float, default=0.0, metavar='S',
                   help='a guard: stop before an epoch that would end past S seconds; the model then depends on '
                   'the machine\'s speed (default 0: none; no clock decides the default model)')
    r = p.add_argument_group('rbf model (K-MPC baseline)')
    r.add_argument('--centers', type=int, default=100, help='RBF centres (default 100)')
    r.add_argument('--width', type=float, default=0.5, help='Gaussian sigma, normalised units (default 0.5)')
    r.add_argument('--ridge', type=float, default=1e-6, help='ridge, per sample (default 1e-6)')
    r.add_argument('--center-method', choices=('kmeans', 'sample'), default='kmeans')
    p.kind_groups = {'deep': d, 'rbf': r}
    return p


def given_options(argv):
    """The dests the command line sets itself: parsed again with every default suppressed."""
    probe = build_parser()
    for action in probe._actions:
        action.default = argparse.SUPPRESS
    return set(vars(probe.parse_args(argv)))


def misplaced_options(parser, argv, kind):
    """One line if an option of the other kind is given (it would be ignored), else ''."""
    given = given_options(argv)
    for other, group in parser.kind_groups.items():
        names = [a.option_strings[0] for a in group._group_actions if a.dest in given]
        if other != kind and names:
            return (f"{', '.join(names)} {'applies' if len(names) == 1 else 'apply'} to --kind {other} "
                    f'only, and this is --kind {kind}: drop {"it" if len(names) == 1 else "them"} or '
                    f'train --kind {other}')
    return ''


def run(args, log=print):
    """Everything `train` does; returns the report dict."""
    from .dataset import load_from_args, split_blocks
    resolve_state(args, bags_have(args.bags), log)
    trajs = load_from_args(args)
    log(trajs.summary())
    if args.history or args.input_history or args.pressure_topic:
        from .history import with_state
        trajs = with_state(trajs, args.history, args.input_history)
        log(f'state: tip + {args.history} past tips'
            + (f' + {trajs.n_pressure} pressures ({args.pressure_topic})' if args.pressure_topic else '')
            + f' + {args.input_history} past inputs: n_x = {trajs.n_x}, {trajs.n_tuples} tuples')
    fr = (1.0 - args.val_fraction - args.test_fraction, args.val_fraction, args.test_fraction)
    train, val, test = split_blocks(trajs, fractions=fr, seed=args.seed, n_blocks=args.blocks)
    log(f'split: train {train.n_tuples}, validation {val.n_tuples}, test {test.n_tuples} tuples')
    model, info, history = fit(args.kind, train, val, args, progress=not args.no_progress, log=log)
    metrics = score(model, test, steps=args.steps)
    model.metadata.update(
        options={k: v for k, v in vars(args).items() if k not in ('bags', 'json', 'no_progress', 'device')},
        bags=[str(b) for b in args.bags], bags_hash=bags_hash(args.bags),
        data_fingerprint=trajs.fingerprint(), dt=trajs.dt, tip_topic=args.tip_topic,
        command_topic=args.command_topic,
        split={'train': train.n_tuples, 'val': val.n_tuples, 'test': test.n_tuples},
        training=info, metrics=metrics, spectral_radius=info['spectral_radius'],
        created=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'))
    out = Path(args.out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True)
    model.save(out)
    curve = None
    if history:
        from .train_deep import plot_history
        curve = plot_history(history, out.with_suffix('.png'), f'deep Koopman {model.model_id}')
    log(f"\ntrained {model.kind} model {model.model_id} in {info['seconds']:.1f} s"
        + (f" ({info['epochs_run']} epochs, best {info['best_epoch']}; {info['stopped']})"
           if args.kind == 'deep' else '') + f"; spectral radius of A {info['spectral_radius']:.5f}")
    log('test split:\n' + format_table(metrics))
    log(f'model written to {out}' + (f', training curve {curve}' if curve else ''))
    report = {'model': str(out), 'model_id': model.model_id, 'kind': model.kind,
              'train_seconds': info['seconds'], 'curve': str(curve) if curve else None,
              'split': model.metadata['split'], 'metrics': metrics,
              'spectral_radius': info['spectral_radius'],
              **({k: info[k] for k in ('epochs_run', 'best_epoch', 'stopped')} if args.kind == 'deep' else {})}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    return report


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    misplaced = misplaced_options(parser, argv, args.kind)
    if misplaced:                       # an option of the other kind would be ignored silently
        print(f'train: error: {misplaced}', file=sys.stderr)
        return 2
    if args.kind == 'deep':
        try:                            # before the bags are read: a GPU asked for and absent fails at once
            device.resolve(args.device)
        except device.DeviceError as e:
            print(f'train: error: {e}', file=sys.stderr)
            return 2
    from .dataset import DatasetError
    try:
        run(args)
    except (DatasetError, ValueError, OSError) as e:
        print(f'train: error: {e}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
