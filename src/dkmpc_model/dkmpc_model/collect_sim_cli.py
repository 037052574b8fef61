"""`ros2 run dkmpc_model collect_sim --tuples N --out BAG`: a training bag from the simulator, in-process.

The command line of data/collect_sim.py (what the bag holds, and how it is timed, is said there).
"""
import argparse
import sys
from pathlib import Path

from dkmpc_model.data import bag_io
from dkmpc_model.data.collect_sim import collect, default_excite_yaml, load_excite_config
from dkmpc_model.data.excitation import SIGNALS, ExcitationConfig, ExcitationError


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog='collect_sim', description='Collect a training bag from the chordata_sim simulator in-process: '
        'the same excitation, topics, types, stamps and log times as a live sim + excite + record run, '
        'much faster than real time.')
    ap.add_argument('--tuples', type=int, required=True, help='stop when the bag holds this many usable '
                    '(x_k, u_k, x_k+1) tuples (the paper: 45607)')
    ap.add_argument('--out', '-o', required=True, help='output bag folder (must not exist)')
    ap.add_argument('--seed', type=int, default=0, help='seed of the excitation and of the simulator noise '
                    '(default 0)')
    ap.add_argument('--storage', '-s', default='mcap', choices=bag_io.STORAGES, help='default mcap')
    ap.add_argument('--excite-config', default=None, help='excite parameter file (default: the installed '
                    'config/excite.yaml); duration_s and count are ignored: the run stops at --tuples')
    ap.add_argument('--signal', choices=SIGNALS, default=None,
                    help='kind of excitation, over the file\'s `signal`: random (the paper\'s: levels held 0.3-2 s), '
                    'multiscale (levels held 0.1-5 s, log-uniform), multisine, mix (multiscale and multisine '
                    'alternating every 20 s); see the dkmpc_model README')
    ap.add_argument('--sim-config', default=None, help='chordata_sim parameter file (default: its defaults)')
    ap.add_argument('--plant', default='pcc', choices=('pcc', 'rod'), help='the simulator\'s mechanics: pcc '
                    '(its PCC model, default) or rod (a Cosserat rod in PyElastica, same pneumatics and tracker)')
    ap.add_argument('--state-rate-hz', type=float, default=None,
                    help='pressure state rate (default: the tracker rate, as the sim node)')
    ap.add_argument('--no-progress', action='store_true', help='no progress bar')
    args = ap.parse_args(argv)
    try:
        exc_path = args.excite_config if args.excite_config is not None else default_excite_yaml()
        excitation = load_excite_config(exc_path)
        if args.signal:
            excitation = ExcitationConfig.from_dict({**excitation.to_dict(), 'signal': args.signal})
        sim_config = None
        if args.sim_config:
            from chordata_sim.config import SimConfig
            sim_config = SimConfig.from_yaml(args.sim_config)
        if Path(args.out).exists():
            raise ValueError(f'{args.out} exists already: choose a new output folder')
        res = collect(args.out, args.tuples, args.seed, args.storage, excitation, sim_config,
                      args.state_rate_hz, progress=not args.no_progress, plant=args.plant)
    except (ValueError, ExcitationError, bag_io.BagIOError) as err:
        print(f'collect_sim: {err}', file=sys.stderr)
        return 2
    msgs = ', '.join(f'{t}: {n}' for t, n in res['messages'].items())
    print(f"collect_sim: {res['tuples']} tuples in {res['sim_s']:.1f} s of simulated time "
          f"({res['dropouts']} dropped frames) in {res['wall_s']:.1f} s; wrote {args.out} ({msgs})",
          file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
