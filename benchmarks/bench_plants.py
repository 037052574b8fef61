"""The pipeline judged on two plants: chordata_sim's PCC model and the Cosserat rod (issue 22).

    ./dkmpc bench plants [--fresh] [--quick] [--seed 0] [--tuples 45607]

For each plant (PLANTS) a paper-size training bag (`collect_sim --plant P --tuples 45607 --seed 0`)
and a test bag (seed 1, 8000 tuples), and on each training bag a DK-MPC and a K-MPC model trained
with the demo's command (`train BAG --kind deep|rbf --seed 0`: the default state, the default
training).  The PCC side is the demo's cache, runs/cache/seed0-n45607 (sim_dataset,
dkmpc-h2i2.npz, kmpc-h2i2.npz), reused as it is; the rod side is runs/cache/rod-seed0-n45607.
Missing bags and models are made (the bags into .partial folders, then renamed).

Every model is then judged on every plant (2 x 2 x 2 rows): its prediction error on that plant's
test bag (`score --steps 10`) and the real `evaluate --plant Q`: O, T, H, U; the circle at
100 mm/s; 60 mm set-point steps, with the default controller settings (no retuning across plants).
The off-diagonal rows (trained on one plant, controlling the other) are the sim-to-sim gap.
Prints the table and the K-MPC / DK-MPC ratios; writes runs/bench_plants/results.json and
results.md.  A failing step is reported in its row and the others go on.

--quick: 3000-tuple bags, 2 epochs, only O and the steps: checks that the bench works.
"""
import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')     # as evaluate: step times
os.environ.setdefault('OMP_NUM_THREADS', '1')

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_dynamics as bd

ROOT = Path(__file__).resolve().parents[1]
PLANTS = ('pcc', 'rod')
PLANT_NAME = {'pcc': 'PCC (chordata_sim)', 'rod': 'rod (PyElastica)'}
FILE_PREFIX_OF_KIND = {'deep': 'dkmpc', 'rbf': 'kmpc'}       # kind -> the demo's model file prefix
EXPERIMENTS = {
    'letters': ['--trajectory', 'O,T,H,U'],
    'fast_0.10': ['--trajectory', 'circle', '--speed', '0.10'],
    'steps': ['--trajectory', 'steps', '--step-size', '0.06'],
}
QUICK_EXPERIMENTS = {'letters': ['--trajectory', 'O'], 'steps': EXPERIMENTS['steps']}
COLUMNS = [
    ('pred1_mm', '1-step', 2), ('pred10_mm', '10-step', 2),
    ('O', 'O', 2), ('T', 'T', 2), ('H', 'H', 2), ('U', 'U', 2), ('letters_avg', 'OTHU avg', 2),
    ('circle_0.10', 'circ 100', 2), ('overshoot_mm', 'ovs', 2), ('overshoot_max_mm', 'ovs max', 2),
    ('settle_s', 'settle', 2), ('step_p50_us', 'p50 us', 0),
]
RATIO_KEYS = [('letters_avg', 'OTHU avg', 2), ('circle_0.10', 'circ 100', 2), ('overshoot_mm', 'ovs', 2)]


def cache_dir(plant, seed, tuples):
    """The demo's cache for the PCC plant; its rod twin beside it."""
    return ROOT / 'runs' / 'cache' / (f'seed{seed}-n{tuples}' if plant == 'pcc' else f'rod-seed{seed}-n{tuples}')


def ensure_bag(bag, plant, tuples, seed):
    return bd.ensure_bag(bag, tuples, seed, ['--plant', plant], f' on {plant}')


def ensure_model(cache, bag, kind, seed, epochs, fresh, tag='h2i2'):
    """The demo's model file in the cache, or trained now with the demo's command (--quick: 2 epochs)."""
    model = cache / f'{FILE_PREFIX_OF_KIND[kind]}-{tag}.npz'
    if model.exists() and not fresh:
        return model, None
    print(f'=== training {model}', flush=True)
    t0 = time.monotonic()
    cmd = [bd.exe('dkmpc_model', 'train'), str(bag), '--kind', kind, '--out', str(model), '--seed', str(seed),
           '--no-progress'] + (['--epochs', str(epochs)] if epochs and kind == 'deep' else [])
    bd.run_logged(cmd, cache / f'train-{FILE_PREFIX_OF_KIND[kind]}.log')
    secs = time.monotonic() - t0
    print(f'    {secs:.0f} s', flush=True)
    return model, secs


def judge(model, train_plant, kind, plant, ctx):
    """One row: the model trained on train_plant, judged on plant."""
    name = f'{train_plant}->{plant} {bd.CONTROLLER[kind]}'
    row = {'row': name, 'trained_on': train_plant, 'plant': plant, 'kind': kind, 'controller': bd.CONTROLLER[kind],
           'model': str(model), 'cells': {}, 'failed': {}}
    out = ctx['out'] / f'{train_plant}-{kind}-on-{plant}'
    score = None
    try:
        js = out / 'score.json'
        bd.run_logged([bd.exe('dkmpc_model', 'score'), '--model', str(model), str(ctx['test_bags'][plant]),
                       '--steps', '10', '--json', str(js)], out / 'score.log')
        score = json.loads(js.read_text())
    except Exception as e:       # noqa: BLE001 - a failed step is reported, the bench goes on
        row['failed']['score'] = str(e)
        print(f'!!! {name}: score failed: {e}', flush=True)
    results = bd.run_experiments(name, model, ctx['experiments'], ['--plant', plant], ctx['seed'], out, row)
    row['cells'] = bd.cells_of(None, score, results)
    return row


def ratios(rows):
    """{'<trained>-><plant>': {key: K-MPC / DK-MPC}} where both rows have the cell."""
    by = {(r['trained_on'], r['plant'], r['kind']): r['cells'] for r in rows}
    out = {}
    for tp in dict.fromkeys((r['trained_on'], r['plant']) for r in rows):
        deep, rbf = by.get((*tp, 'deep'), {}), by.get((*tp, 'rbf'), {})
        got = {k: rbf[k] / deep[k] for k, _, _ in RATIO_KEYS
               if isinstance(deep.get(k), (int, float)) and isinstance(rbf.get(k), (int, float)) and deep[k] > 0}
        if got:
            out[f'{tp[0]}->{tp[1]}'] = got
    return out


def ratio_lines(rat, markdown=False):
    return bd.table_lines([{'row': k, 'cells': v} for k, v in rat.items()], RATIO_KEYS, markdown, first='trained->plant')


def main(argv=None):
    ap = argparse.ArgumentParser(prog='./dkmpc bench plants', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--fresh', action='store_true', help='train the models again (the bags are kept)')
    ap.add_argument('--quick', action='store_true', help='a tiny run that checks the bench works')
    ap.add_argument('--seed', type=int, default=0, help='training data, training and simulator seed (default 0)')
    ap.add_argument('--tuples', type=int, default=None, help='training tuples per plant (default 45607; --quick 3000)')
    ap.add_argument('--test-seed', type=int, default=1)
    ap.add_argument('--test-tuples', type=int, default=None, help='test tuples (default 8000; --quick 2000)')
    ap.add_argument('--out', type=Path, default=None, help='default runs/bench_plants (--quick: runs/bench_plants/quick)')
    args = ap.parse_args(argv)
    t_start = time.monotonic()
    tuples = args.tuples or (3000 if args.quick else 45607)
    test_tuples = args.test_tuples or (2000 if args.quick else 8000)
    out = args.out or ROOT / 'runs' / 'bench_plants' / ('quick' if args.quick else '')
    ctx = dict(out=out, seed=args.seed, experiments=QUICK_EXPERIMENTS if args.quick else EXPERIMENTS, test_bags={})
    models, train_s = {}, {}
    for plant in PLANTS:
        cache = cache_dir(plant, args.seed, tuples) / ('quick' if args.quick else '')
        bag = ensure_bag(cache_dir(plant, args.seed, tuples) / 'sim_dataset', plant, tuples, args.seed)
        ctx['test_bags'][plant] = ensure_bag(cache_dir(plant, args.test_seed, test_tuples) / 'sim_dataset', plant,
                                             test_tuples, args.test_seed)
        for kind in bd.KINDS:
            models[plant, kind], train_s[plant, kind] = ensure_model(cache, bag, kind, args.seed,
                                                                     2 if args.quick else None, args.fresh)
    rows = [judge(models[tp, kind], tp, kind, plant, ctx) for tp in PLANTS for kind in bd.KINDS for plant in PLANTS]
    rows.sort(key=lambda r: (r['trained_on'] != r['plant'], r['plant'], r['trained_on'], r['kind']))
    rat = ratios(rows)
    expected = bd.expected_cells(ctx['experiments'])
    title = (f'Two plants: training seed{args.seed}-n{tuples} per plant, test seed{args.test_seed}-n{test_tuples}'
             + (' (--quick: 2 epochs, not figures to quote)' if args.quick else ''))
    notes = ['Rows: trained on -> evaluated on, controller.  Errors in mm (mean tip-reference distance; prediction: '
             'RMSE on the evaluated plant\'s test bag, 1 and 10 steps); circ 100: circle at 100 mm/s; ovs: 60 mm '
             'steps overshoot mean/max, settle: mean settle time into 1 mm (never: not all settled); p50: MPC step '
             'time on O.  Default controller settings everywhere (no retuning per plant).']
    table = bd.table_lines(rows, COLUMNS, expected=expected)
    print(f'\n{title}\n' + '\n'.join(notes) + '\n\n' + '\n'.join(table))
    print('\nK-MPC / DK-MPC\n' + '\n'.join(ratio_lines(rat)))
    for r in rows:
        if r['failed']:
            print(f'FAILED {r["row"]}: {bd.row_failed_text(r)}')
    out.mkdir(parents=True, exist_ok=True)
    meta = {'title': title, 'notes': notes, 'seed': args.seed, 'quick': args.quick, 'experiments': ctx['experiments'],
            'models': {f'{p}-{k}': str(m) for (p, k), m in models.items()},
            'train_seconds': {f'{p}-{k}': s for (p, k), s in train_s.items() if s is not None},
            'test_bags': {p: str(b) for p, b in ctx['test_bags'].items()}, 'seconds': time.monotonic() - t_start}
    (out / 'results.json').write_text(json.dumps({**meta, 'rows': rows, 'ratios_kmpc_over_dkmpc': rat}, indent=1))
    md = [f'# {title}', '', *notes, '', *bd.table_lines(rows, COLUMNS, markdown=True, expected=expected), '',
          'K-MPC / DK-MPC:', '', *ratio_lines(rat, markdown=True), '']
    (out / 'results.md').write_text('\n'.join(md))
    print(f'\nwrote {out / "results.json"} and results.md ({time.monotonic() - t_start:.0f} s)')
    return 1 if any(r['failed'] for r in rows) else 0


if __name__ == '__main__':
    sys.exit(main())
