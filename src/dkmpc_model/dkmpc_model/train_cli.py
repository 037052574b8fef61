"""`train BAG... --kind deep|rbf --out MODEL`: fit a Koopman model on bags, score it, save it.

The command line: its options, which are refused together, and the state and fit configurations they
give; what training does is training/pipeline.py (train_model), called once with them.
"""
import argparse
import json
import sys
from pathlib import Path

from dkmpc_model.bag_options import add_topic_options
from dkmpc_model.training import device
from dkmpc_model.training.pipeline import (
    DEFAULT_LATENT,
    DEFAULT_STATE,
    PAPER_LATENT,
    PAPER_STATE,
    StateChoice,
    default_latent,
    train_model,
)


def state_choice(args):
    """The state the options choose: --paper-state, or --history / --input-history / --pressure-topic over
    the default state (ValueError for options that contradict each other or a negative count)."""
    if args.paper_state:
        given = [n for n, v in (('--history', args.history), ('--input-history', args.input_history),
                                ('--pressure-topic', args.pressure_topic)) if v not in (None, 0, 'none')]
        if given:
            raise ValueError(f'--paper-state is the tip alone: drop {", ".join(given)}')
        return PAPER_STATE
    counts = {}
    for k in ('history', 'input_history'):
        counts[k] = getattr(DEFAULT_STATE, k) if getattr(args, k) is None else getattr(args, k)
        if counts[k] < 0:
            raise ValueError(f'--{k.replace("_", "-")} must be >= 0, got {counts[k]}')
    topic = args.pressure_topic
    if topic is None:
        topic = DEFAULT_STATE.pressure_topic
    elif topic.lower() in ('none', ''):
        topic = None
    return StateChoice(counts['history'], counts['input_history'], topic)


def deep_config(args, state=None):
    """The deep fit's TrainConfig of the options (state: the options' state_choice unless given)."""
    from dkmpc_model.models.losses import LossWeights
    from dkmpc_model.models.network import NetConfig
    from dkmpc_model.training.deep import TrainConfig
    weights = LossWeights(recon=args.lambda_recon, pred=args.lambda_pred, linear=args.lambda_linear,
                          l2=args.lambda_l2, decoded=0.0 if args.paper_loss else args.lambda_decoded)
    latent = args.latent or default_latent(state or state_choice(args))
    net = NetConfig(n_z=latent, encoder_widths=tuple(args.widths),
                    decoder_widths=tuple(args.decoder_widths or args.widths))
    chosen = dict(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, schedule=args.schedule,
                  updates=args.updates, patience=args.patience)
    base = TrainConfig.paper() if args.paper_hyperparameters else TrainConfig()
    chosen = {k: (getattr(base, k) if v is None else v) for k, v in chosen.items()}
    return TrainConfig(**chosen, m=args.m, seed=args.seed, threads=args.threads, time_limit_s=args.time_limit,
                       decoded_metric=args.decoded_metric, reconstruct=args.reconstruct, weights=weights, net=net)


def rbf_config(args):
    """The RBF fit's RBFConfig of the options."""
    from dkmpc_model.training.rbf import RBFConfig
    return RBFConfig(n_centers=args.centers, width=args.width, ridge=args.ridge,
                     centers=args.center_method, seed=args.seed)


def build_parser():
    p = argparse.ArgumentParser(
        prog='train', description='Fit a deep Koopman (or RBF Koopman) model on bags; score it on '
        'the held-out test split; write the model file (numpy .npz, see dkmpc_model.models.model_file).')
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
                   help=f'state: the tip now and D earlier samples (default {DEFAULT_STATE.history}; '
                   '0 with the options below: the paper\'s state, the tip alone); see the README')
    p.add_argument('--input-history', type=int, default=None, metavar='K',
                   help=f'state: also the K previous inputs u_(k-1)..u_(k-K) (default {DEFAULT_STATE.input_history})')
    p.add_argument('--pressure-topic', default=None, metavar='TOPIC',
                   help='state: also the measured pressures of this dkmpc_msgs/PressureState topic, paired '
                   'with each tip sample (the last stamped at or before it); "none": no pressures (default: '
                   f'{DEFAULT_STATE.pressure_topic or "none"})')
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
    d.add_argument('--reconstruct', choices=('state', 'tips'), default='state',
                   help='what the reconstruction and decoded terms weigh: the whole state (default) or its tips '
                   'alone (not the past inputs: for a long --input-history)')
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
    """train_model with the parsed options; returns the report dict."""
    state = state_choice(args)
    config = deep_config(args, state) if args.kind == 'deep' else rbf_config(args)
    # what the file records as the options: the command line's, with the state it chose
    options = {k: v for k, v in vars(args).items() if k not in ('bags', 'json', 'no_progress', 'device')}
    options.update(history=state.history, input_history=state.input_history, pressure_topic=state.pressure_topic)
    return train_model(args.bags, args.out, args.kind, config, state=state, tip_topic=args.tip_topic,
                       command_topic=args.command_topic, tip_fields=args.tip_fields,
                       command_fields=args.command_fields,
                       fractions=(1.0 - args.val_fraction - args.test_fraction, args.val_fraction, args.test_fraction),
                       blocks=args.blocks, seed=args.seed, steps=args.steps, device=args.device, options=options,
                       progress=not args.no_progress, log=log)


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
            device.resolve_device(args.device)
        except device.DeviceError as e:
            print(f'train: error: {e}', file=sys.stderr)
            return 2
    from dkmpc_model.data.dataset import DatasetError
    try:
        report = run(args)
        if args.json:
            Path(args.json).write_text(json.dumps(report, indent=2))
    except (DatasetError, ValueError, OSError) as e:
        print(f'train: error: {e}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
