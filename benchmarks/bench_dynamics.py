"""State variants of the model on the same data and seeds: one table (issue 11, item 5).

    ./dkmpc bench dynamics [--variants paper,h2,h2i2,h2i2p] [--time-limit S] [--fresh] [--quick]

Training data: the demo's dataset (runs/cache/seed0-n45607/sim_dataset, collected with
`collect_sim --tuples 45607 --seed 0` if missing, as bench_table1 does); test data: a second bag
from another seed (runs/cache/seed1-n8000/sim_dataset), cached too.  For every variant of the
state (VARIANTS below) a deep model (DK-MPC) and an RBF model (K-MPC) are trained with the real
`train` executable and cached in runs/cache/seed0-n45607/dynamics/<variant>-<kind>.npz, with a
sidecar .json that keeps the training report (its time) and the train command (a changed command
trains again).  Each row is then scored on the test bag (`score`) and run through the
experiments with the real `evaluate` (--out runs/bench_dynamics/<row>/<experiment>/, --no-plots):
O, T, H, U at the default speed; circle and figure8 at 0.05 and 0.10 m/s; 60 mm steps; O with
a 0.2 kg payload.  Prints one table (and the K-MPC / DK-MPC ratio on the fast paths), writes
runs/bench_dynamics/results.json and results.md.  A row whose training, scoring or experiment
fails prints the error and shows as failed; the others go on.

--quick: a 3000-tuple training bag (runs/cache/seed0-n3000) and a 2000-tuple test bag, 2 epochs,
the variants paper and h2i2p, only O and the steps; out in runs/bench_dynamics/quick/.  For
checking that the bench works (under a minute once the bags are there), not for its figures.
"""
import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')     # as bench_table1 and evaluate: step times
os.environ.setdefault('OMP_NUM_THREADS', '1')

import argparse
import json
import math
import shutil
import subprocess
import sys
import time
from pathlib import Path

from dkmpc_common import topics

ROOT = Path(__file__).resolve().parents[1]

# ---- what is compared: edit here -----------------------------------------------------------
# name -> train options of the state, and per kind the controller settings: `sets` are evaluate's
# --set KEY=VALUE overrides (on top of config/mpc.yaml), `config` an mpc parameter file for
# evaluate's --config (a bare file name: the installed dkmpc_controller/config/<name>; else a path).
# The richer states use config/mpc.yaml as it is (its defaults were chosen on h2i2, both kinds);
# the paper's state its own files (the latent cost; K-MPC with a heavier input-rate penalty).
VARIANTS = {
    'paper': {'train': ['--paper-state'],
              'deep': {'sets': [], 'config': 'paper_state.yaml'},
              'rbf': {'sets': [], 'config': 'kmpc.yaml'}},
    'h2': {'train': ['--history', '2', '--input-history', '0'],
           'deep': {'sets': []},
           'rbf': {'sets': []}},
    'h2i2': {'train': ['--history', '2', '--input-history', '2'],          # the default state
             'deep': {'sets': []},
             'rbf': {'sets': []}},
    'h2i2p': {'train': ['--history', '2', '--input-history', '2', '--pressure-topic', topics.resolved(topics.PRESSURE_STATE)],
              'deep': {'sets': []},
              'rbf': {'sets': []}},
}
KINDS = ('deep', 'rbf')
CONTROLLER = {'deep': 'DK-MPC', 'rbf': 'K-MPC'}
QUICK_VARIANTS = ('paper', 'h2i2p')

# experiment -> evaluate options (besides --model, --out, --seed, --no-plots, the row's settings)
EXPERIMENTS = {
    'letters': ['--trajectory', 'O,T,H,U'],
    'fast_0.05': ['--trajectory', 'circle,figure8', '--speed', '0.05'],
    'fast_0.10': ['--trajectory', 'circle,figure8', '--speed', '0.10'],
    'steps': ['--trajectory', 'steps', '--step-size', '0.06'],
    'payload': ['--trajectory', 'O', '--sim-set', 'arm.payload_kg=0.2'],
}
QUICK_EXPERIMENTS = {'letters': ['--trajectory', 'O'], 'steps': EXPERIMENTS['steps']}
FAST = [('circle', '0.05'), ('figure8', '0.05'), ('circle', '0.10'), ('figure8', '0.10')]

# the table: (cell key, header, decimals); cells come from cells_of()
COLUMNS = [
    ('train_s', 'train s', 1), ('pred1_mm', '1-step', 2), ('pred10_mm', '10-step', 2),
    ('O', 'O', 2), ('T', 'T', 2), ('H', 'H', 2), ('U', 'U', 2), ('letters_avg', 'OTHU avg', 2),
    *[(f'{t}_{v}', f'{"circ" if t == "circle" else "fig8"} {v[1:]}', 2) for t, v in FAST],
    ('overshoot_mm', 'ovs', 2), ('overshoot_max_mm', 'ovs max', 2), ('settle_s', 'settle', 2),
    ('rise_s', 'rise', 2), ('payload_O', 'O 0.2kg', 2), ('step_p50_us', 'p50 us', 0), ('step_p99_us', 'p99 us', 0),
]
EXPERIMENT_OF = {'O': 'letters', 'T': 'letters', 'H': 'letters', 'U': 'letters', 'letters_avg': 'letters',
                 'step_p50_us': 'letters', 'step_p99_us': 'letters',
                 **{f'{t}_{v}': f'fast_{v}' for t, v in FAST},
                 'overshoot_mm': 'steps', 'overshoot_max_mm': 'steps', 'settle_s': 'steps', 'rise_s': 'steps',
                 'payload_O': 'payload', 'train_s': 'train', 'pred1_mm': 'score', 'pred10_mm': 'score'}
NEVER = 'never'       # settle: not every step settled
RATIO_TITLE = 'K-MPC / DK-MPC mean error on the fast paths'


# ---- pure logic: cells, table, ratios (tested in test/test_bench_dynamics.py) ----------------
def cells_of(train=None, score=None, experiments=None):
    """The table's cells of one row from train's report, score's JSON and {experiment: evaluate
    rows}; a cell whose source is missing is absent, settle None (not every step settled) is NEVER."""
    c = {}
    if train:
        c['train_s'] = train.get('train_seconds')
    if score:
        c['pred1_mm'], c['pred10_mm'] = score.get('one_step_rmse_mm'), score.get('n_step_rmse_mm')
    for name, rows in (experiments or {}).items():
        by = {r['trajectory']: r for r in rows}
        if name == 'letters':
            for t in 'OTHU':
                if t in by:
                    c[t] = by[t]['mean_error_mm']
            if all(t in by for t in 'OTHU'):
                c['letters_avg'] = sum(by[t]['mean_error_mm'] for t in 'OTHU') / 4
            if 'O' in by:
                c['step_p50_us'], c['step_p99_us'] = by['O']['step_p50_us'], by['O']['step_p99_us']
        elif name.startswith('fast_'):
            v = name[len('fast_'):]
            for t in ('circle', 'figure8'):
                if t in by:
                    c[f'{t}_{v}'] = by[t]['mean_error_mm']
        elif name == 'steps' and 'steps' in by:
            r = by['steps']
            c.update(overshoot_mm=r.get('overshoot_mm'), overshoot_max_mm=r.get('overshoot_max_mm'),
                     rise_s=r.get('rise_s'), settle_s=NEVER if r.get('settle_s') is None else r['settle_s'])
        elif name == 'payload' and 'O' in by:
            c['payload_O'] = by['O']['mean_error_mm']
    return c


def fmt(v, decimals):
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return 'nan'
    return f'{v:.{decimals}f}'


def expected_cells(experiments):
    """The cell keys a run of these experiments ({name: evaluate options}) fills when all goes well."""
    fake = {}
    for name, opts in experiments.items():
        trajs = opts[opts.index('--trajectory') + 1].split(',') if '--trajectory' in opts else []
        fake[name] = [{'trajectory': t, 'mean_error_mm': 0.0, 'step_p50_us': 0.0, 'step_p99_us': 0.0,
                       'settle_s': 0.0} for t in trajs]
    return set(cells_of({'train_seconds': 0.0}, {'one_step_rmse_mm': 0.0, 'n_step_rmse_mm': 0.0}, fake))


def cell_text(row, key, decimals, expected=None):
    """A cell: its value; 'FAIL' where it was to be run (expected; None: any) and the step it comes
    from (or the training) failed; '-' where it was not run."""
    if key in row['cells']:
        return fmt(row['cells'][key], decimals)
    failed = row.get('failed', {})
    if (expected is None or key in expected) and (EXPERIMENT_OF.get(key) in failed or 'train' in failed):
        return 'FAIL'
    return '-'


def table_lines(rows, columns=COLUMNS, markdown=False, expected=None, first='row'):
    """The table of rows ({'row', 'cells', 'failed'}), as text lines (aligned) or markdown."""
    heads = [first] + [h for _, h, _ in columns]
    body = [[r['row']] + [cell_text(r, k, d, expected) for k, _, d in columns] for r in rows]
    if markdown:
        return (['| ' + ' | '.join(heads) + ' |', '|' + '|'.join(['---'] + ['---:'] * len(columns)) + '|']
                + ['| ' + ' | '.join(b) + ' |' for b in body])
    w = [max(len(x) for x in col) for col in zip(heads, *body)]
    line = lambda cells: cells[0].ljust(w[0]) + ''.join(f'  {c:>{n}}' for c, n in zip(cells[1:], w[1:]))
    return [line(heads)] + [line(b) for b in body]


def ratios(rows):
    """{variant: {'circle_0.05': K-MPC / DK-MPC mean error, ...}} where both rows have the cell."""
    by = {(r['variant'], r['kind']): r['cells'] for r in rows}
    out = {}
    for variant in dict.fromkeys(r['variant'] for r in rows):
        deep, rbf = by.get((variant, 'deep'), {}), by.get((variant, 'rbf'), {})
        got = {}
        for t, v in FAST:
            k = f'{t}_{v}'
            a, b = deep.get(k), rbf.get(k)
            if isinstance(a, (int, float)) and isinstance(b, (int, float)) and a > 0:
                got[k] = b / a
        if got:
            out[variant] = got
    return out


def ratio_lines(rat, markdown=False):
    cols = [(f'{t}_{v}', f'{"circ" if t == "circle" else "fig8"} {v[1:]}', 2) for t, v in FAST]
    rows = [{'row': variant, 'cells': r} for variant, r in rat.items()]
    return table_lines(rows, cols, markdown, first='variant')


def row_failed_text(row):
    return '; '.join(f'{k}: {v}' for k, v in row.get('failed', {}).items())


# ---- running the executables ------------------------------------------------------------------
def exe(pkg, name):
    from dkmpc_ros.processes import executable_path
    return str(executable_path(pkg, name))


class StepFailed(Exception):
    pass


def run_logged(cmd, log):
    """Run cmd with its output into log; StepFailed (exit code and the log's tail) if it fails."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, 'w') as fh:
        fh.write('$ ' + ' '.join(cmd) + '\n')
        fh.flush()
        r = subprocess.run(cmd, stdout=fh, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        tail = [ln for ln in log.read_text().splitlines()[1:] if ln.strip()][-2:]
        raise StepFailed(f'{Path(cmd[0]).name} exit {r.returncode}: ' + ' | '.join(tail) + f' (log {log})')


def ensure_bag(bag, tuples, seed, options=(), what=''):
    """The collect_sim bag at bag (collected if missing, with `options` such as --plant or --signal;
    into a .partial folder, then renamed, so an interrupted collection is never taken for a bag)."""
    if (bag / 'metadata.yaml').exists():
        return bag
    part = bag.with_name(bag.name + '.partial')
    shutil.rmtree(part, ignore_errors=True)
    shutil.rmtree(bag, ignore_errors=True)
    part.parent.mkdir(parents=True, exist_ok=True)
    print(f'=== collecting {tuples} tuples{what} (seed {seed}) -> {bag}', flush=True)
    t0 = time.monotonic()
    run_logged([exe('dkmpc_model', 'collect_sim'), '--tuples', str(tuples), '--out', str(part),
                '--seed', str(seed), '--no-progress', *options], bag.parent / f'{bag.name}.collect.log')
    part.rename(bag)
    print(f'    {time.monotonic() - t0:.0f} s', flush=True)
    return bag


def train_command(bag, variant, kind, out, report, seed, time_limit, epochs):
    cmd = [exe('dkmpc_model', 'train'), str(bag), '--kind', kind, '--out', str(out), '--seed', str(seed),
           '--json', str(report), '--no-progress', *VARIANTS[variant]['train']]
    if kind == 'deep':
        cmd += (['--threads', '1'] + (['--time-limit', f'{time_limit:g}'] if time_limit else [])
                + (['--epochs', str(epochs)] if epochs else []))
    return cmd


def ensure_model(models_dir, bag, variant, kind, seed, time_limit, epochs, fresh, log):
    """(model path, train report) from the cache, or trained now.  The sidecar <name>.json holds the
    train command (without the executable's path) and train's --json report."""
    name = f'{variant}-{kind}'
    model, side = models_dir / f'{name}.npz', models_dir / f'{name}.json'
    tmp_report = models_dir / f'{name}.report.json'
    cmd = train_command(bag, variant, kind, model, tmp_report, seed, time_limit, epochs)
    key = [Path(cmd[0]).name] + cmd[1:]
    if not fresh and model.exists() and side.exists():
        cached = json.loads(side.read_text())
        if cached.get('command') == key:
            return model, cached['report']
        print(f'    {name}: the cached model was trained with another command: training again', flush=True)
    models_dir.mkdir(parents=True, exist_ok=True)
    print(f'=== training {name} -> {model} (log {log})', flush=True)
    t0 = time.monotonic()
    run_logged(cmd, log)
    report = json.loads(tmp_report.read_text())
    tmp_report.unlink()
    side.write_text(json.dumps({'command': key, 'report': report}, indent=1))
    print(f'    {report["train_seconds"]:.0f} s of training ({time.monotonic() - t0:.0f} s in all)', flush=True)
    return model, report


def controller_args(settings):
    args = [a for s in settings.get('sets', []) for a in ('--set', s)]
    config = settings.get('config')
    if config and '/' not in config:
        from ament_index_python.packages import get_package_share_directory
        config = str(Path(get_package_share_directory('dkmpc_controller')) / 'config' / config)
    return args + (['--config', config] if config else [])


def run_experiments(name, model, experiments, extra_args, seed, out, row):
    """Each experiment (name -> evaluate options) with the real `evaluate` on model (extra_args after the
    options: controller settings, a plant), written to out/<experiment>/ -> {experiment: results rows};
    a failed one goes into row['failed'] and the others go on; row['outputs'] gets each results.json."""
    results = {}
    for exp, opts in experiments.items():
        d = out / exp
        t0 = time.monotonic()
        try:
            shutil.rmtree(d, ignore_errors=True)
            run_logged([exe('dkmpc_controller', 'evaluate'), '--model', str(model), *opts, *extra_args,
                        '--seed', str(seed), '--no-plots', '--out', str(d)], d.parent / f'{exp}.log')
            results[exp] = json.loads((d / 'results.json').read_text())
            row.setdefault('outputs', {})[exp] = str(d / 'results.json')
            print(f'    {name} {exp}: ' + ', '.join(f'{r["trajectory"]} {r["mean_error_mm"]:.2f} mm'
                                                  for r in results[exp]) + f' ({time.monotonic() - t0:.0f} s)',
                  flush=True)
        except Exception as e:   # noqa: BLE001
            row['failed'][exp] = str(e)
            print(f'!!! {name} {exp}: {e}', flush=True)
    return results

def score_on(name, model, bag, out, row):
    """`score --steps 10` of model on bag (its JSON, also summed up in row['score']), or None with the
    failure in row['failed']."""
    try:
        js = out / 'score.json'
        run_logged([exe('dkmpc_model', 'score'), '--model', str(model), str(bag), '--steps', '10',
                    '--json', str(js)], out / 'score.log')
        score = json.loads(js.read_text())
    except Exception as e:       # noqa: BLE001 - a failed score is reported, the bench goes on
        row['failed']['score'] = str(e)
        print(f'!!! {name}: score failed: {e}', flush=True)
        return None
    row['score'] = {k: score.get(k) for k in ('one_step_rmse_mm', 'n_step_rmse_mm', 'n_step_mean_mm', 'samples',
                                               'persistence_one_step_rmse_mm', 'persistence_n_step_rmse_mm')}
    return score


def run_row(variant, kind, ctx):
    """One (variant, kind) row: train (or the cache), score, the experiments.  Failures are recorded
    in row['failed'] (a failed training ends the row), never raised."""
    name = f'{variant}-{kind}'
    settings = VARIANTS[variant][kind]
    row = {'row': name, 'variant': variant, 'kind': kind, 'controller': CONTROLLER[kind],
           'train_options': VARIANTS[variant]['train'], 'controller_settings': settings,
           'cells': {}, 'failed': {}, 'outputs': {}}
    out = ctx['out'] / name
    try:
        model, report = ensure_model(ctx['models'], ctx['train_bag'], variant, kind, ctx['seed'],
                                     ctx['time_limit'], ctx['epochs'], ctx['fresh'], out / 'train.log')
    except Exception as e:       # noqa: BLE001 - a failed row is reported, the bench goes on
        row['failed']['train'] = str(e)
        print(f'!!! {name}: training failed: {e}', flush=True)
        return row
    row['model'], row['train'] = str(model), report
    score = score_on(name, model, ctx['test_bag'], out, row)
    results = run_experiments(name, model, ctx['experiments'], controller_args(settings), ctx['seed'], out, row)
    row['cells'] = cells_of(report, score, results)
    return row


def write_results(out, rows, rat, meta, expected):
    out.mkdir(parents=True, exist_ok=True)
    (out / 'results.json').write_text(json.dumps({**meta, 'rows': rows, 'ratios_kmpc_over_dkmpc': rat}, indent=1))
    md = [f'# {meta["title"]}', '', *meta['notes'], '', *table_lines(rows, markdown=True, expected=expected), '']
    if rat:
        md += [RATIO_TITLE + ':', '', *ratio_lines(rat, markdown=True), '']
    failed = [r for r in rows if r['failed']]
    if failed:
        md += ['Failed:', ''] + [f'- {r["row"]}: {row_failed_text(r)}' for r in failed] + ['']
    (out / 'results.md').write_text('\n'.join(md))


def main(argv=None):
    ap = argparse.ArgumentParser(prog='./dkmpc bench dynamics', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--variants', default=None, help=f'comma list of {",".join(VARIANTS)} (default all; '
                    f'--quick: {",".join(QUICK_VARIANTS)})')
    ap.add_argument('--time-limit', type=float, default=0.0,
                    help="deep training's time-limit guard, s (default 0: none, train's own)")
    ap.add_argument('--fresh', action='store_true', help='train the models again (the seeded datasets are kept)')
    ap.add_argument('--quick', action='store_true', help='a tiny run that checks the bench works (minutes)')
    ap.add_argument('--seed', type=int, default=0, help='training data, training and simulator seed (default 0)')
    ap.add_argument('--tuples', type=int, default=None, help='training tuples (default 45607; --quick 3000)')
    ap.add_argument('--test-seed', type=int, default=1, help='seed of the test bag (default 1)')
    ap.add_argument('--test-tuples', type=int, default=None, help='test tuples (default 8000; --quick 2000)')
    ap.add_argument('--out', type=Path, default=None,
                    help='default runs/bench_dynamics (--quick: runs/bench_dynamics/quick)')
    args = ap.parse_args(argv)
    t_start = time.monotonic()
    names = [v.strip() for v in (args.variants or ','.join(QUICK_VARIANTS if args.quick else VARIANTS)).split(',')
             if v.strip()]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        ap.error(f'unknown variant(s) {", ".join(unknown)}: choose from {", ".join(VARIANTS)}')
    tuples = args.tuples or (3000 if args.quick else 45607)
    test_tuples = args.test_tuples or (2000 if args.quick else 8000)
    cache = ROOT / 'runs' / 'cache' / f'seed{args.seed}-n{tuples}'
    out = args.out or ROOT / 'runs' / 'bench_dynamics' / ('quick' if args.quick else '')
    ctx = dict(out=out, seed=args.seed, time_limit=args.time_limit, fresh=args.fresh,
               epochs=2 if args.quick else None, models=cache / ('dynamics-quick' if args.quick else 'dynamics'),
               experiments=QUICK_EXPERIMENTS if args.quick else EXPERIMENTS)
    ctx['train_bag'] = ensure_bag(cache / 'sim_dataset', tuples, args.seed)
    ctx['test_bag'] = ensure_bag(ROOT / 'runs' / 'cache' / f'seed{args.test_seed}-n{test_tuples}' / 'sim_dataset',
                                 test_tuples, args.test_seed)
    rows = []
    for variant in names:
        for kind in KINDS:
            rows.append(run_row(variant, kind, ctx))
    rat = ratios(rows)
    title = (f'State variants: train seed{args.seed}-n{tuples}, test seed{args.test_seed}-n{test_tuples}'
             + (' (--quick: 2 epochs, not figures to quote)' if args.quick else ''))
    notes = ['Errors in mm (mean tip-reference distance; prediction: RMSE on the test bag), times in s, '
             'step p50/p99 in us (from the O run).  ovs: steps overshoot mean/max; settle: mean settle time '
             '(never: not every step settled into 1 mm); rise: to 90 %.  FAIL: that step failed; -: not run.',
             'Deep: train defaults, --threads 1' + (f' --time-limit {args.time_limit:g}' if args.time_limit else '')
             + (' --epochs 2' if args.quick else '') + '; controller settings per row in results.json '
             '(controller_settings).']
    expected = expected_cells(ctx['experiments'])
    print(f'\n{title}\n' + '\n'.join(notes) + '\n\n' + '\n'.join(table_lines(rows, expected=expected)))
    print(f'\n{RATIO_TITLE}\n' + '\n'.join(ratio_lines(rat)) if rat else
          f'\n{RATIO_TITLE}: none (no variant has both rows on the fast paths)')
    for r in rows:
        if r['failed']:
            print(f'FAILED {r["row"]}: {row_failed_text(r)}')
    meta = {'title': title, 'notes': notes, 'seed': args.seed, 'train_bag': str(ctx['train_bag']),
            'test_bag': str(ctx['test_bag']), 'time_limit_s': args.time_limit, 'quick': args.quick,
            'experiments': ctx['experiments'], 'seconds': time.monotonic() - t_start}
    write_results(out, rows, rat, meta, expected)
    print(f'\nwrote {out / "results.json"} and results.md ({time.monotonic() - t_start:.0f} s)')
    return 1 if any(r['failed'] for r in rows) else 0


if __name__ == '__main__':
    sys.exit(main())
