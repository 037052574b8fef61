"""./dkmpc demo: the paper on the simulator, end to end.

1. collect the paper's dataset (45,607 tuples) from the simulator in-process (collect_sim)
2. train DK-MPC (deep Koopman) and K-MPC (RBF Koopman) on it (train, the default state: the tip
   now and 2 earlier samples with the 2 previous inputs)
3. run the trajectory experiments O, T, H, U, targets and print Table I (evaluate): both
   models with the same controller settings (config/mpc.yaml), as in the paper; then both on
   the fast paths (circle and figure-8 at 100 mm/s) and 60 mm set-point steps
4. bring up the real node graph (sim, reference, mpc) for a short live run of "O" over DDS
   and print its error (evaluate --graph)

The dataset and the models are cached under runs/cache/ (keyed by seed and size), so a second
run skips steps 1-2 unless --fresh.  The paper's own state (the tip alone) is
`./dkmpc bench table1`; every state side by side is `./dkmpc bench dynamics`.  Every run writes into a new folder runs/<time>/.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER_TUPLES = 45607


def exe(pkg, name):
    from dkmpc_ros.processes import ExecutableNotFound, executable_path
    try:
        return str(executable_path(pkg, name))
    except ExecutableNotFound as e:
        sys.exit(f'demo: {e}')


def run(title, cmd, log=None):
    print(f'\n=== {title}\n$ {" ".join(Path(c).name if i == 0 else c for i, c in enumerate(cmd))}', flush=True)
    t0 = time.monotonic()
    r = subprocess.run(cmd)
    dt = time.monotonic() - t0
    if r.returncode != 0:
        sys.exit(f'demo: FAILED at "{title}" (exit code {r.returncode})')
    print(f'--- {title}: {dt:.1f} s', flush=True)
    return dt


def training_recipe(kind, seed):
    """What decides a cached model besides the bag: train's defaults for the kind (a changed default,
    such as the deep schedule, trains the demo's models again) and the seed."""
    from dkmpc_model.training.pipeline import DEFAULT_STATE
    if kind == 'deep':
        from dkmpc_model.training.deep import TrainConfig
        defaults = TrainConfig().to_dict()
    else:
        from dkmpc_model.training.rbf import RBFConfig
        defaults = RBFConfig().to_dict()
    state = {'history': DEFAULT_STATE.history, 'input_history': DEFAULT_STATE.input_history,
             'pressure': DEFAULT_STATE.pressure_topic is not None}
    return json.loads(json.dumps({'kind': kind, 'seed': seed, 'state': state, 'defaults': defaults}))


def main():
    ap = argparse.ArgumentParser(prog='./dkmpc demo', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--fresh', action='store_true', help='collect and train again even if cached')
    ap.add_argument('--seed', type=int, default=0, help='seed of collection, training and experiments')
    ap.add_argument('--tuples', type=int, default=PAPER_TUPLES, help='dataset size (the paper: 45607)')
    ap.add_argument('--trajectories', default='O,T,H,U,targets')
    ap.add_argument('--no-live', action='store_true', help='skip the live run over DDS')
    ap.add_argument('--out', type=Path, default=None, help='run folder (default runs/<time>)')
    args = ap.parse_args()

    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', '42')
    t_start = time.monotonic()
    run_dir = args.out or ROOT / 'runs' / time.strftime('%Y%m%d-%H%M%S')
    run_dir.mkdir(parents=True, exist_ok=True)
    cache = ROOT / 'runs' / 'cache' / f'seed{args.seed}-n{args.tuples}'
    if args.fresh and cache.exists():
        shutil.rmtree(cache)
    cache.mkdir(parents=True, exist_ok=True)
    bag = cache / 'sim_dataset'
    from dkmpc_model.training.pipeline import DEFAULT_STATE
    tag = f"h{DEFAULT_STATE.history}i{DEFAULT_STATE.input_history}" + ('p' if DEFAULT_STATE.pressure_topic else '')
    models = {'dkmpc': cache / f'dkmpc-{tag}.npz', 'kmpc': cache / f'kmpc-{tag}.npz'}   # the default state
    timings = {}

    if (bag / 'metadata.yaml').exists():
        print(f'=== dataset: cached {bag} (use --fresh to collect again)')
    else:
        shutil.rmtree(bag, ignore_errors=True)
        timings['collect_s'] = run(f'collect {args.tuples} tuples from the simulator',
                                   [exe('dkmpc_model', 'collect_sim'), '--tuples', str(args.tuples),
                                    '--out', str(bag), '--seed', str(args.seed)])
    for name, kind in (('dkmpc', 'deep'), ('kmpc', 'rbf')):
        recipe = training_recipe(kind, args.seed)
        side = models[name].with_suffix('.recipe.json')
        if models[name].exists() and side.exists() and json.loads(side.read_text()) == recipe:
            print(f'=== model {name}: cached {models[name]}')
            continue
        if models[name].exists():
            print(f'=== model {name}: the cached {models[name].name} was trained with another recipe: training again')
        timings[f'train_{name}_s'] = run(f'train {name} ({kind})',
                                         [exe('dkmpc_model', 'train'), str(bag), '--kind', kind,
                                          '--out', str(models[name]), '--seed', str(args.seed)])
        side.write_text(json.dumps(recipe, indent=1, sort_keys=True) + '\n')

    model_args = [a for name in ('dkmpc', 'kmpc') for a in ('--model', str(models[name]))]
    timings['evaluate_s'] = run('trajectory experiments (Table I)',
                                [exe('dkmpc_controller', 'evaluate'), *model_args,
                                 '--trajectory', args.trajectories, '--out', str(run_dir),
                                 '--seed', str(args.seed)])
    timings['evaluate_fast_s'] = run('fast paths at 100 mm/s',
                                     [exe('dkmpc_controller', 'evaluate'), *model_args, '--trajectory',
                                      'circle,figure8', '--speed', '0.1', '--out', str(run_dir / 'fast'),
                                      '--seed', str(args.seed)])
    timings['evaluate_steps_s'] = run('60 mm set-point steps',
                                      [exe('dkmpc_controller', 'evaluate'), *model_args, '--trajectory', 'steps',
                                       '--step-size', '0.06', '--out', str(run_dir / 'steps'), '--seed', str(args.seed)])
    if not args.no_live:
        timings['live_s'] = run('live run of "O" over DDS (sim, reference, mpc as processes)',
                                [exe('dkmpc_controller', 'evaluate'), '--model', str(models['dkmpc']),
                                 '--trajectory', 'O', '--graph', '--out', str(run_dir / 'live'),
                                 '--seed', str(args.seed)])
    timings['total_s'] = time.monotonic() - t_start
    (run_dir / 'demo_timings.json').write_text(json.dumps(timings, indent=2) + '\n')
    print(f'\ndemo: done in {timings["total_s"]:.0f} s; results, plots and results.json in {run_dir}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
