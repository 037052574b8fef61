"""The control step (KoopmanMPC.step: state, encoder, estimator, targets, QP, clip), p50 / p99 in
microseconds and as a ratio to the QP alone in the same run, at H = 10, 20, 30, for the QP backends
side by side (DAQP, OSQP sparse, OSQP condensed), in one run.

    ./dkmpc bench mpc_step [--model M ...] [--trajectory O] [--seed 0] [--horizons 10,20]
                           [--solvers daqp] [--paths lean,general] [--floor] [--set KEY=VALUE ...]

Each figure comes from a closed-loop run on the simulator (in-process, "O" by default), so the
QPs are the ones the controller really solves, warm-started, with active bounds where the
trajectory needs them; the tracking error of each run is printed alongside.  The stages are the
StepReport's (timing.py): encode, estimate, target, qp (the solver alone is the QP column).

--paths: lean (the default step, lean.py) and/or general (the step's parts called one by one: the
reference the lean step is tested against, and what serves cost latent and the sparse OSQP).
--floor: also time the deep encoder's chain alone (lean path) and print the floor of the lean step's
design, encoder + estimate stage (the two folded products and their fills) + QP; the wrapper that
times the encoder adds about 0.2 us to the step.
--cpu: also the thread CPU time of each step and of each solve (time.thread_time around
KoopmanMPC.step and the solver's solve_f / solve), p50 / p99 and their ratio: on a shared machine the
wall-time p99 is another process's time slice (a few ms), the CPU time's is the step's own.

Models: the arguments, else the demo's cached DK-MPC and K-MPC (runs/cache/seed0-n45607/
dkmpc-h2i2.npz, kmpc-h2i2.npz; else dkmpc.npz, kmpc.npz), else it says how to make them.
"""
import os

# One BLAS thread: the per-step products are small, and a multi-threaded OpenBLAS on a busy
# machine turned the H=30 step p50 from 0.7 ms into 9 ms (README, "Step time").  Set before numpy.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import argparse
import contextlib
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / 'runs' / 'cache' / 'seed0-n45607'
DEFAULT_MODELS = (('dkmpc-h2i2.npz', 'dkmpc.npz'), ('kmpc-h2i2.npz', 'kmpc.npz'))   # the demo's, else train's


@contextlib.contextmanager
def general_path():
    """run_in_process's controller without its lean step (every step through the general path)."""
    from dkmpc_controller import closed_loop_in_process
    from dkmpc_controller.mpc import KoopmanMPC

    class General(KoopmanMPC):
        def __init__(self, *args, **kw):
            super().__init__(*args, **kw)
            self.lean = None
    closed_loop_in_process.KoopmanMPC = General
    try:
        yield
    finally:
        closed_loop_in_process.KoopmanMPC = KoopmanMPC


@contextlib.contextmanager
def cpu_times(steps, solves):
    """The thread CPU time of every KoopmanMPC.step into `steps` and of every solve into `solves` (s)."""
    from dkmpc_controller import solvers
    from dkmpc_controller.mpc import KoopmanMPC
    patched = []

    def timed(cls, name, into):
        f = getattr(cls, name)

        def wrapper(*args, **kw):
            t0 = time.thread_time()
            out = f(*args, **kw)
            into.append(time.thread_time() - t0)
            return out
        setattr(cls, name, wrapper)
        patched.append((cls, name, f))
    timed(KoopmanMPC, 'step', steps)
    for cls in (solvers.DAQPSolver, solvers.OSQPCondensedSolver):
        timed(cls, 'solve_f', solves)       # both paths solve through it (solve computes f, then solve_f)
    timed(solvers.OSQPSparseSolver, 'solve', solves)
    try:
        yield
    finally:
        for cls, name, f in patched:
            setattr(cls, name, f)


@contextlib.contextmanager
def timed_encoder(times):
    """DeepChain.encode timed into `times` (s)."""
    from dkmpc_controller.lean import DeepChain
    encode = DeepChain.encode

    def timed(self, out):
        t0 = time.perf_counter()
        encode(self, out)
        times.append(time.perf_counter() - t0)
    DeepChain.encode = timed
    try:
        yield
    finally:
        DeepChain.encode = encode


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--model', action='append', help='model artifact(s) (default: the demo cache)')
    ap.add_argument('--trajectory', default='O')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--horizons', default='10,20,30')
    ap.add_argument('--solvers', default='daqp,osqp,osqp_condensed')
    ap.add_argument('--paths', default='lean', help='lean, general or both (comma-separated)')
    ap.add_argument('--floor', action='store_true', help="time the encoder's chain alone: the lean step's floor")
    ap.add_argument('--cpu', action='store_true', help='also the thread CPU time of the steps and the solves')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE', help='controller setting')
    args = ap.parse_args(argv)
    paths_run = args.paths.split(',')
    if not set(paths_run) <= {'lean', 'general'}:
        ap.error(f'--paths: lean and/or general, got {args.paths!r}')

    from dkmpc_controller.closed_loop_in_process import run_in_process
    from dkmpc_controller.evaluate_cli import default_config_path, load_settings, parse_sets
    from dkmpc_controller.trajectories import make_trajectory
    from dkmpc_model.models.koopman_model import load_model
    paths = args.model or [str(p) for p in (next((CACHE / n for n in names if (CACHE / n).exists()), None)
                                            for names in DEFAULT_MODELS) if p is not None]
    if not paths:
        print(f'bench mpc_step: no model given and none cached in {CACHE}; run ./dkmpc demo (or ./dkmpc bench '
              'table1) first, or pass --model', file=sys.stderr)
        return 2
    settings, _ = load_settings(None, parse_sets(args.set), paths[0])
    base, lead = settings.mpc_config(), settings.reference_lead_s
    base.time_limit_s = 0.0
    traj = make_trajectory(args.trajectory)
    print(f'control step (KoopmanMPC.step), closed loop on "{args.trajectory}", seed {args.seed}, one BLAS thread; '
          f'other settings: {default_config_path()}; load average {os.getloadavg()[0]:.1f}')
    print(f'{"model":<24}{"H":>4}{"solver":>16}{"path":>9}{"step p50":>10}{"step p99":>10}{"QP p50":>8}{"QP p99":>8}'
          f'{"ratio p50":>10}{"p99":>6}{"iters":>7}{"fallbk":>7}{"err mm":>8}   p50 of the stages (us): '
          'encode estimate target qp' + ('; encoder alone, floor' if args.floor else '')
          + ('; CPU time p50 / p99: step, solve, ratios' if args.cpu else ''))
    for path in paths:
        m = load_model(path)
        for H in (int(h) for h in args.horizons.split(',')):
            for solver in args.solvers.split(','):
                for which in paths_run:
                    cfg = type(base)(**{**base.to_dict(), 'horizon': H, 'solver': solver})
                    enc: list[float] = []
                    cpu_step: list[float] = []
                    cpu_qp: list[float] = []
                    with contextlib.ExitStack() as stack:
                        if which == 'general':
                            stack.enter_context(general_path())
                        elif args.floor:
                            stack.enter_context(timed_encoder(enc))
                        if args.cpu:
                            stack.enter_context(cpu_times(cpu_step, cpu_qp))
                        r = run_in_process(m, traj, cfg, seed=args.seed, reference_lead_s=lead)
                    mt = r.metrics()
                    q = np.percentile(r.solve_s * 1e6, [50, 99])
                    st = {k: float(np.percentile(r.stages[k], 50) * 1e6) for k in ('encode', 'estimate', 'target', 'qp')}
                    line = (f'{m.kind + " " + m.model_id:<24}{H:>4}{solver:>16}{which:>9}{mt["step_p50_us"]:>10.0f}'
                            f'{mt["step_p99_us"]:>10.0f}{q[0]:>8.0f}{q[1]:>8.0f}{mt["step_p50_us"] / q[0]:>10.2f}'
                            f'{mt["step_p99_us"] / q[1]:>6.2f}{np.mean(r.iterations):>7.1f}{mt["fallbacks"]:>7d}'
                            f'{mt["mean_error_mm"]:>8.2f}   ' + ' '.join(f'{v:.0f}' for v in st.values()))
                    if enc:
                        e = float(np.percentile(enc, 50) * 1e6)
                        floor = e + st['estimate'] + q[0]
                        line += f'; {e:.0f}, {floor:.0f} = {floor / q[0]:.2f} x QP'
                    if cpu_step and cpu_qp:
                        a, b = (np.percentile(np.asarray(v) * 1e6, [50, 99]) for v in (cpu_step, cpu_qp))
                        line += (f'; {a[0]:.0f} / {a[1]:.0f}, {b[0]:.0f} / {b[1]:.0f}, '
                                 f'{a[0] / b[0]:.2f} / {a[1] / b[1]:.2f}')
                    print(line, flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
