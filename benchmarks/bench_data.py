"""How much robot time a good model costs: the data-efficiency curve (issue 25, item 3).

    ./dkmpc bench data [--minutes 5,10,20,38,76] [--signals random,multiscale,multisine,mix]
                       [--seeds 0] [--fresh] [--quick]

For every excitation kind (collect_sim --signal, dkmpc_model README "Excitation") and every length
of collection (minutes of excitation at 20 Hz; 38 min is the paper's 45,607 tuples) a fresh bag is
collected on the simulator at the point's seed and a deep model trained on it with train's
defaults (the default state; training stops at its own convergence rule, so no point depends on
the machine's speed).  Each model is scored on one independent bag (the `bench dynamics` test bag:
seed 1, 8000 tuples of the paper's random excitation) and run with the real `evaluate`: "O", the
circle at 100 mm/s and the 60 mm steps, with the default controller settings.

Bags and models are cached in runs/cache/data/<signal>-<minutes>min-seed<seed>/ (the random
38-minute bag of seed 0 is the demo's, reused).  Prints the table and, per kind, the shortest
collection whose model tracks "O" within 1 mm; writes runs/bench_data/results.json, results.md
and curve.png.  A failing step is reported in its row and the others go on.

--quick: 30 s and 60 s of two kinds, 2 epochs, only "O": checks that the bench works.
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
RATE_HZ = 20.0
PAPER_MINUTES, PAPER_TUPLES = 38, 45607
MINUTES = (5, 10, 20, 38, 76)
SIGNALS = ('random', 'multiscale', 'multisine', 'mix')
GOAL_MM = 1.0          # the lab's question: minutes of excitation for 1 mm on "O"
EXPERIMENTS = {'letters': ['--trajectory', 'O'],
               'fast_0.10': ['--trajectory', 'circle', '--speed', '0.10'],
               'steps': bd.EXPERIMENTS['steps']}
QUICK = {'minutes': (0.5, 1.0), 'signals': ('random', 'multisine'), 'experiments': {'letters': ['--trajectory', 'O']}}
COLUMNS = [('tuples', 'tuples', 0), ('train_s', 'train s', 1), ('epochs', 'epochs', 0),
           ('pred1_mm', '1-step', 2), ('pred10_mm', '10-step', 2), ('O', 'O', 2),
           ('circle_0.10', 'circ 100', 2), ('overshoot_mm', 'ovs', 2), ('settle_s', 'settle', 2)]


# ---- pure logic (tested in test/test_bench_data.py) ------------------------------------------
def tuples_of(minutes):
    """Usable tuples of a collection this many minutes long at 20 Hz (38: the paper's count)."""
    return PAPER_TUPLES if minutes == PAPER_MINUTES else int(round(minutes * 60 * RATE_HZ))


def point_dir(signal, minutes, seed):
    """The cache folder of one point; the demo's bag is the random 38-minute one of seed 0."""
    if signal == 'random' and minutes == PAPER_MINUTES:
        return ROOT / 'runs' / 'cache' / f'seed{seed}-n{PAPER_TUPLES}'
    return ROOT / 'runs' / 'cache' / 'data' / f'{signal}-{minutes:g}min-seed{seed}'


def minutes_for(rows, goal_mm=GOAL_MM, key='O'):
    """{signal: the shortest collection (minutes) whose model's `key` error is <= goal_mm on every seed
    of that length, or None}: a length counts only where all its seeds reach the goal."""
    by = {}
    for r in rows:
        v = r['cells'].get(key)
        ok = isinstance(v, (int, float)) and v <= goal_mm
        by.setdefault(r['signal'], {}).setdefault(r['minutes'], []).append(ok)
    return {s: min((m for m, oks in lengths.items() if all(oks)), default=None) for s, lengths in by.items()}


def answer_lines(found, goal_mm=GOAL_MM):
    out = []
    for signal, m in found.items():
        out.append(f'{signal}: {m:g} min of excitation for "O" within {goal_mm:g} mm' if m is not None else
                   f'{signal}: no collection on the curve reached {goal_mm:g} mm on "O"')
    return out


def mean_over_seeds(rows, key):
    """{signal: ([minutes], [mean of key over the seeds])} for the curve, lengths sorted."""
    acc = {}
    for r in rows:
        v = r['cells'].get(key)
        if isinstance(v, (int, float)):
            acc.setdefault(r['signal'], {}).setdefault(r['minutes'], []).append(v)
    return {s: ([m for m in sorted(d)], [sum(d[m]) / len(d[m]) for m in sorted(d)]) for s, d in acc.items()}


def plot_curve(rows, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    panels = [('O', '"O" mean error [mm]'), ('circle_0.10', 'circle at 100 mm/s [mm]'),
              ('pred1_mm', '1-step prediction RMSE [mm]'), ('pred10_mm', '10-step prediction RMSE [mm]')]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6))
    for ax, (key, label) in zip(axes, panels):
        for signal, (ms, vs) in mean_over_seeds(rows, key).items():
            ax.plot(ms, vs, 'o-', label=signal)
        if key == 'O':
            ax.axhline(GOAL_MM, color='grey', lw=0.8, ls='--')
        ax.set_xscale('log')
        lengths = sorted({r['minutes'] for r in rows})
        ax.set_xticks(lengths, [f'{m:g}' for m in lengths])
        ax.minorticks_off()
        ax.set_xlabel('minutes of excitation')
        ax.set_title(label, fontsize=10)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ---- running the executables ------------------------------------------------------------------
def ensure_model(d, bag, seed, epochs, fresh):
    """(model, train's report) from the point's cache, or trained now with train's defaults."""
    model, side = d / 'dkmpc.npz', d / 'dkmpc.json'
    cmd = [bd.exe('dkmpc_model', 'train'), str(bag), '--kind', 'deep', '--out', str(model), '--seed', str(seed),
           '--no-progress', '--json', str(d / 'dkmpc.report.json')] + (['--epochs', str(epochs)] if epochs else [])
    # the command and train's defaults: a changed default (the schedule, the rate) trains again
    from dkmpc_model.training.deep import TrainConfig
    key = [Path(cmd[0]).name] + cmd[1:] + [json.dumps(TrainConfig().to_dict(), sort_keys=True)]
    if not fresh and model.exists() and side.exists() and json.loads(side.read_text()).get('command') == key:
        return model, json.loads(side.read_text())['report']
    print(f'=== training {model}', flush=True)
    bd.run_logged(cmd, d / 'train.log')
    report = json.loads((d / 'dkmpc.report.json').read_text())
    side.write_text(json.dumps({'command': key, 'report': report}, indent=1))
    print(f'    {report["train_seconds"]:.0f} s, {report.get("epochs_run")} epochs ({report.get("stopped")})', flush=True)
    return model, report


def run_point(signal, minutes, seed, ctx):
    name = f'{signal} {minutes:g} min seed {seed}'
    row = {'row': name, 'signal': signal, 'minutes': minutes, 'seed': seed, 'cells': {'tuples': tuples_of(minutes)},
           'failed': {}, 'outputs': {}}
    d = point_dir(signal, minutes, seed)
    try:
        bag = bd.ensure_bag(d / 'sim_dataset', tuples_of(minutes), seed, ['--signal', signal], f' of {signal}')
        model, report = ensure_model(d / ('quick' if ctx['quick'] else ''), bag, seed, ctx['epochs'], ctx['fresh'])
    except Exception as e:       # noqa: BLE001 - a failed point is reported, the bench goes on
        row['failed']['train'] = str(e)
        print(f'!!! {name}: {e}', flush=True)
        return row
    row['model'], row['train'] = str(model), report
    out = ctx['out'] / f'{signal}-{minutes:g}min-seed{seed}'
    score = bd.score_on(name, model, ctx['test_bag'], out, row)
    results = bd.run_experiments(name, model, ctx['experiments'], [], seed, out, row)
    row['cells'].update(bd.cells_of(report, score, results), epochs=report.get('epochs_run'))
    row['stopped'] = report.get('stopped')
    return row


def write_results(out, rows, title, notes, expected, seconds):
    """results.json, results.md and curve.png of the rows so far (rewritten after every point)."""
    out.mkdir(parents=True, exist_ok=True)
    found = minutes_for(rows)
    meta = {'title': title, 'notes': notes, 'minutes_for_1mm_on_O': found, 'seconds': seconds}
    (out / 'results.json').write_text(json.dumps({**meta, 'rows': rows}, indent=1))
    (out / 'results.md').write_text('\n'.join([f'# {title}', '', *notes, '',
                                               *bd.table_lines(rows, COLUMNS, markdown=True, expected=expected,
                                                               first='point'),
                                               '', *answer_lines(found), '']))
    plot_curve(rows, out / 'curve.png')


def main(argv=None):
    ap = argparse.ArgumentParser(prog='./dkmpc bench data', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--minutes', default=None, help='comma list of collection lengths, minutes (default '
                    + ','.join(map(str, MINUTES)) + ')')
    ap.add_argument('--signals', default=None, help=f'comma list of {",".join(SIGNALS)} (default all)')
    ap.add_argument('--seeds', default='0', help='comma list of seeds: collection, training, simulator (default 0)')
    ap.add_argument('--fresh', action='store_true', help='train again (the bags are kept)')
    ap.add_argument('--quick', action='store_true', help='a tiny run that checks the bench works')
    ap.add_argument('--out', type=Path, default=None, help='default runs/bench_data (--quick: runs/bench_data/quick)')
    args = ap.parse_args(argv)
    t_start = time.monotonic()
    minutes = [float(m) for m in args.minutes.split(',')] if args.minutes else list(QUICK['minutes'] if args.quick else MINUTES)
    minutes = [int(m) if m == int(m) else m for m in minutes]
    signals = args.signals.split(',') if args.signals else list(QUICK['signals'] if args.quick else SIGNALS)
    unknown = [s for s in signals if s not in SIGNALS]
    if unknown:
        ap.error(f'unknown signal(s) {", ".join(unknown)}: choose from {", ".join(SIGNALS)}')
    seeds = [int(s) for s in args.seeds.split(',')]
    out = args.out or ROOT / 'runs' / 'bench_data' / ('quick' if args.quick else '')
    test_tuples = 2000 if args.quick else 8000
    ctx = dict(out=out, fresh=args.fresh, quick=args.quick, epochs=2 if args.quick else None,
               experiments=QUICK['experiments'] if args.quick else EXPERIMENTS,
               test_bag=bd.ensure_bag(ROOT / 'runs' / 'cache' / f'seed1-n{test_tuples}' / 'sim_dataset', test_tuples, 1))
    title = 'Data efficiency: minutes of excitation against model quality' + (' (--quick: not figures to quote)'
                                                                               if args.quick else '')
    notes = [f'Deep models with train\'s defaults; prediction RMSE on {ctx["test_bag"]} (random excitation, '
             'seed 1); O, circle at 100 mm/s and 60 mm steps (ovs: overshoot mean, settle: mean settle time) '
             'with evaluate\'s defaults, simulator seed = the point\'s seed. Errors in mm, times in s.']
    expected = bd.expected_cells(ctx['experiments'])
    rows = []
    for m in minutes:                     # shortest first: an interrupted run still compares every kind
        for signal in signals:
            for seed in seeds:
                rows.append(run_point(signal, m, seed, ctx))
                write_results(out, rows, title, notes, expected, time.monotonic() - t_start)
    found = minutes_for(rows)
    lines = bd.table_lines(rows, COLUMNS, expected=expected, first='point')
    print(f'\n{title}\n' + '\n'.join(notes) + '\n\n' + '\n'.join(lines) + '\n\n' + '\n'.join(answer_lines(found)))
    for r in rows:
        if r['failed']:
            print(f'FAILED {r["row"]}: {bd.row_failed_text(r)}')
    curve = out / 'curve.png'
    print(f'\nwrote {out / "results.json"}, results.md and {curve} ({time.monotonic() - t_start:.0f} s)')
    return 1 if any(r['failed'] for r in rows) else 0


if __name__ == '__main__':
    sys.exit(main())
