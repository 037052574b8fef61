"""Table I on the simulator: DK-MPC vs K-MPC of the paper's state, trained on the same 45,607 tuples.

    ./dkmpc bench table1 [--seed 0] [--tuples 45607] [--trajectory O,T,H,U] [--fresh]

The dataset comes from the demo's cache (runs/cache/seed<S>-n<N>/sim_dataset); both models are
trained there with `train --paper-state` (the tip alone, latent 12: the paper's model) as
dkmpc-paper.npz and kmpc-paper.npz (minutes, once).  The default state's figures are
`./dkmpc bench dynamics`.  Then `evaluate` runs in-process for:
  1. both models with config/paper_state.yaml on config/mpc.yaml (the paper's latent cost; the
     integral offset-free option on),
  2. both models without the offset-free option (the paper's plain Eq. 11 controller),
  3. K-MPC with settings tuned for it (config/kmpc.yaml: heavier input-rate penalty), since the
     paper-state settings were chosen on DK-MPC,
and prints each table; results.json and plots go to runs/bench_table1/<config>/.
"""
import os

# One BLAS thread: the per-step products are small, and a multi-threaded OpenBLAS on a busy
# machine turned the H=30 step p50 from 0.7 ms into 9 ms (README, "Step time").  Set before numpy.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER_TUPLES = 45607


def exe(pkg, name):
    from dkmpc_ros.processes import executable_path
    return str(executable_path(pkg, name))


def ensure_models(seed, tuples, fresh):
    cache = ROOT / 'runs' / 'cache' / f'seed{seed}-n{tuples}'
    if fresh and cache.exists():
        shutil.rmtree(cache)
    cache.mkdir(parents=True, exist_ok=True)
    bag = cache / 'sim_dataset'
    if not (bag / 'metadata.yaml').exists():
        shutil.rmtree(bag, ignore_errors=True)
        print(f'=== collecting {tuples} tuples -> {bag}', flush=True)
        subprocess.run([exe('dkmpc_model', 'collect_sim'), '--tuples', str(tuples), '--out', str(bag),
                        '--seed', str(seed), '--no-progress'], check=True)
    models = {}
    for name, kind in (('dkmpc', 'deep'), ('kmpc', 'rbf')):
        path = cache / f'{name}-paper.npz'
        if not path.exists():
            print(f'=== training {name} ({kind}, the paper\'s state) -> {path}', flush=True)
            subprocess.run([exe('dkmpc_model', 'train'), str(bag), '--kind', kind, '--out', str(path),
                            '--paper-state', '--seed', str(seed), '--no-progress'], check=True)
        models[name] = path
    return models


def config_file(name):
    from ament_index_python.packages import get_package_share_directory
    return str(Path(get_package_share_directory('dkmpc_controller')) / 'config' / name)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seed', type=int, default=0, help='dataset, training and simulator seed')
    ap.add_argument('--tuples', type=int, default=PAPER_TUPLES)
    ap.add_argument('--trajectory', default='O,T,H,U')
    ap.add_argument('--fresh', action='store_true', help='collect and train again')
    ap.add_argument('--out', default=str(ROOT / 'runs' / 'bench_table1'))
    args = ap.parse_args(argv)
    from dkmpc_controller import evaluate_cli
    models = ensure_models(args.seed, args.tuples, args.fresh)
    both = ['--model', str(models['dkmpc']), '--model', str(models['kmpc'])]
    common = ['--trajectory', args.trajectory, '--seed', str(args.seed)]
    paper = ['--config', config_file('paper_state.yaml')]
    runs = [('paper_state', "the paper's state's settings (config/paper_state.yaml)", both, paper),
            ('no_offset_free', 'without the offset-free option (offset_free=none)', both,
             paper + ['--set', 'offset_free=none']),
            ('kmpc_tuned', 'K-MPC with its own settings (config/kmpc.yaml)', ['--model', str(models['kmpc'])],
             ['--config', config_file('kmpc.yaml')])]
    for key, title, model_args, extra in runs:
        print(f'\n##### {title}', flush=True)
        rc = evaluate_cli.main(model_args + common + extra + ['--out', str(Path(args.out) / key)])
        if rc:
            return rc
    print('\npaper (Table I, real robot): DK-MPC 2.79 / 3.38 / 3.15 / 3.13, avg 3.11 mm; '
          'K-MPC 22.03 / 18.50 / 24.04 / 24.97, avg 22.49 mm')
    return 0


if __name__ == '__main__':
    sys.exit(main())
