"""The control step (encode + QP + clip), p50 / p99 in microseconds, at H = 10, 20, 30, for the
QP backends side by side (DAQP, OSQP sparse, OSQP condensed), in one run.

    ./dkmpc bench mpc_step [--model M ...] [--trajectory O] [--seed 0]

Each figure comes from a closed-loop run on the simulator (in-process, "O" by default), so the
QPs are the ones the controller really solves, warm-started, with active bounds where the
trajectory needs them; the tracking error of each run is printed alongside.  Models: the
arguments, else the demo's cached DK-MPC and K-MPC (runs/cache/seed0-n45607/), else it says how
to make them.
"""
import os

# One BLAS thread: the per-step products are small, and a multi-threaded OpenBLAS on a busy
# machine turned the H=30 step p50 from 0.7 ms into 9 ms (README, "Step time").  Set before numpy.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / 'runs' / 'cache' / 'seed0-n45607'


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--model', action='append', help='model artifact(s) (default: the demo cache)')
    ap.add_argument('--trajectory', default='O')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--horizons', default='10,20,30')
    ap.add_argument('--solvers', default='daqp,osqp,osqp_condensed')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE', help='controller setting')
    args = ap.parse_args(argv)

    from dkmpc_controller.closed_loop_in_process import run_in_process
    from dkmpc_controller.evaluate_cli import default_config_path, load_settings, parse_sets
    from dkmpc_controller.trajectories import make_trajectory
    from dkmpc_model.models.koopman_model import load_model
    paths = args.model or [str(p) for p in (CACHE / 'dkmpc.npz', CACHE / 'kmpc.npz') if p.exists()]
    if not paths:
        print(f'bench mpc_step: no model given and none cached in {CACHE}; run ./dkmpc bench table1 '
              '(or ./dkmpc demo) first, or pass --model', file=sys.stderr)
        return 2
    settings, _ = load_settings(None, parse_sets(args.set), paths[0])
    base, lead = settings.mpc_config(), settings.reference_lead_s
    base.time_limit_s = 0.0
    traj = make_trajectory(args.trajectory)
    print(f'control step = encode + QP + clip (KoopmanMPC.step), closed loop on "{args.trajectory}", '
          f'seed {args.seed}; other settings: {default_config_path()}')
    print(f'{"model":<24}{"H":>4}{"solver":>16}{"step p50":>10}{"step p99":>10}{"QP p50":>9}{"QP p99":>9}'
          f'{"iters":>7}{"fallbk":>7}{"err mm":>8}   p50 of the stages (us): encode estimate target qp')
    for path in paths:
        m = load_model(path)
        for H in (int(h) for h in args.horizons.split(',')):
            for solver in args.solvers.split(','):
                cfg = type(base)(**{**base.to_dict(), 'horizon': H, 'solver': solver})
                r = run_in_process(m, traj, cfg, seed=args.seed, reference_lead_s=lead)
                mt = r.metrics()
                q = np.percentile(r.solve_s * 1e6, [50, 99])
                print(f'{m.kind + " " + m.model_id:<24}{H:>4}{solver:>16}{mt["step_p50_us"]:>10.0f}'
                      f'{mt["step_p99_us"]:>10.0f}{q[0]:>9.0f}{q[1]:>9.0f}{np.mean(r.iterations):>7.1f}'
                      f'{mt["fallbacks"]:>7d}{mt["mean_error_mm"]:>8.2f}   '
                      + ' '.join(f'{np.percentile(r.stages[k], 50) * 1e6:.0f}' for k in ('encode', 'estimate',
                                                                                        'target', 'qp')), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
