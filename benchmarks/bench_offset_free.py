"""Issue 21's goals for controller variants on the default models, at simulator seeds 0 and 1.

    ./dkmpc bench offset_free [--variant NAME=[KEY=VALUE[,KEY=VALUE...]]]... [--model M]... [--seeds 0,1]
                              [--config FILE] [--setpoint X,Y,Z] [--hold-s 10] [--quick] [--out DIR]

    ./dkmpc bench offset_free --variant base= --variant kf=offset_free=kalman

A variant is a name and evaluate's --set overrides (on top of config/mpc.yaml and --config); 'base='
(nothing after the '=') is the shipped configuration, the default when no --variant is given.  Several
overrides are separated by commas (a comma inside a value such as [1, 2] is kept).  The models default
to the demo's (runs/cache/seed0-n45607/dkmpc-h2i2.npz for DK-MPC and kmpc-h2i2.npz for K-MPC; make them
with `./dkmpc demo`, whose steps 1-2 collect the dataset and train both).  Every figure is measured
in-process with evaluate's own code (evaluate_cli.main, --no-plots; time_limit_s 0, so a seed gives
one result), for each variant, model and seed:

  - 60 mm set-point steps (`--trajectory steps --step-size 0.06`): the mean overshoot over the steps,
    goal <= 3 mm, and the worst step's settling time into 1 mm of the true tip, goal <= 1.0 s
    ('never': some step never stays within 1 mm until the controller sees the next one, a horizon
    before it); the same for the measured tip beside it (the tracker's noise, 0.25 mm per axis,
    pushes it out of a 1 mm band now and then, whatever the arm does);
  - circle and figure-8 (+-35 mm) at 0.1 m/s: mean error, goal <= 1.5 mm each;
  - O, T, H, U at the default speed: the average of the four mean errors, goal <= 0.8 mm;
  - every plant change of `evaluate --plant-changes` on "O": goal <= 1.5 mm and <= 1.5x the nominal O;
  - the 3 mm tip offset (tracker.bias_m [0.003, 0, 0]) on held set-points: the arm starts at rest
    and holds a set-point for HOLD_S s; over the last WINDOW_S s the steady-state error is
    |mean(measured tip) - reference|, goal <= 0.3 mm.  Two set-points (SETPOINTS), both well inside
    the workspace and the training range, away from its lateral rim: 'mid' (10, 10, 448.5) mm, in the
    letters' plane and in the middle of the shell (the tip reaches z 446.7-449.7 mm there; the bowl
    z(r) = 450 - r^2/600 mm (arm_geometry.bowl_z), on which the circle, figure-8 and steps lie, is near the shell's
    upper edge close to the axis), and 'bowl' (30, 25, 447.46) mm, on the bowl 39 mm from the axis
    (z 445.0-448.0 mm reachable there).  Each, and each less the bias (where the true tip has to
    sit), is statically reachable (Simulator.static_tip at 0-40 kPa; test/test_bench_offset_free.py).
    The offset is lateral (x) because the shell is thin: an offset along z could ask for a true tip
    off it.

What the goal figure measures, with a calibration bias: the controller sees only the measured
(biased) tip, so what it can remove is the offset between the measured tip and the reference; an
offset-free controller drives that to zero and leaves the true tip 3 mm away (the bias, which no
controller can see).  The table reports both: 'measured' (the goal) and 'true tip' (about 3 mm when
the measured offset is removed).  The offset of the mean is the steady-state error; the mean
distance |measured - reference| over the window is reported too, but it cannot go below the
tracker's noise (0.25 mm RMS per axis: E|n| = 0.25 * sqrt(8 / pi) = 0.40 mm in 3-D) whatever the
controller does.  The same hold on the nominal plant (no bias) is shown for comparison.

Each variant and model gets one table: seed 0, seed 1, their mean, the goal, and 'met' when every
seed meets it ('1/2 seeds' when some do).  Writes OUT/results.json and OUT/results.md (OUT default
runs/bench_offset_free; --quick: runs/bench_offset_free/quick), and each evaluate's results.json
under OUT/<variant>/seed<S>/<experiment>/.  A failed experiment is printed and its figures show as
FAIL; the others go on.  The bench prints figures; it asserts nothing about them.

--quick: seed 0 only, the steps, the circle at 0.1 m/s, "O" alone for the letters, the plant changes
payload and tip_offset, and the held set-points: for checking that the bench works (about a minute).
"""
import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')     # as evaluate: one BLAS thread
os.environ.setdefault('OMP_NUM_THREADS', '1')

import argparse
import contextlib
import json
import math
import re
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CACHE = Path('runs') / 'cache' / 'seed0-n45607'
DEFAULT_MODELS = (CACHE / 'dkmpc-h2i2.npz', CACHE / 'kmpc-h2i2.npz')
SEEDS = (0, 1)

# experiment -> evaluate options (besides --model, --seed, --out, --no-plots, the variant's --set)
EXPERIMENTS = {
    'steps': ['--trajectory', 'steps', '--step-size', '0.06'],
    'fast': ['--trajectory', 'circle,figure8', '--speed', '0.1'],
    'letters': ['--trajectory', 'O,T,H,U'],
    'plants': ['--plant-changes', '--trajectory', 'O'],
}
QUICK_EXPERIMENTS = {
    'steps': EXPERIMENTS['steps'],
    'fast': ['--trajectory', 'circle', '--speed', '0.1'],
    'letters': ['--trajectory', 'O'],
    'plants': ['--plant-changes', 'payload,tip_offset', '--trajectory', 'O'],
}
SETPOINTS = {'mid': (0.010, 0.010, 0.4485),      # r = 14 mm, the letters' plane, mid-shell
             'bowl': (0.030, 0.025, 0.44746)}    # r = 39 mm on the bowl (arm_geometry.bowl_z)
HOLD_S, WINDOW_S = 10.0, 2.0
NEVER = 'never'


# ---- the figures and their goals ------------------------------------------------------------
def goals_for(plant_rows=(), setpoints=SETPOINTS):
    """[(key, label, limit or None)] in the table's order; limit None: reported, no goal.  The plant
    changes come from the rows of evaluate --plant-changes ((name, label) pairs, nominal first);
    setpoints: {name: (x, y, z) m} held."""
    g = [('steps_overshoot_mm', '60 mm steps: overshoot, mean over the steps (mm)', 3.0),
         ('steps_settle_true_max_s', '60 mm steps: worst settle into 1 mm, true tip (s)', 1.0),
         ('steps_settle_max_s', '60 mm steps: worst settle into 1 mm, measured tip (s)', None),
         ('circle_0.1_mm', 'circle at 0.1 m/s (mm)', 1.5),
         ('figure8_0.1_mm', 'figure-8 at 0.1 m/s (mm)', 1.5),
         ('letters_avg_mm', 'O/T/H/U average (mm)', 0.8)]
    for name, label in plant_rows:
        if name == 'nominal':
            g.append(('plant_nominal_O_mm', 'plant nominal: O (mm)', 1.5))
            continue
        g += [(f'plant_{name}_O_mm', f'plant {label}: O (mm)', 1.5),
              (f'plant_{name}_ratio', f'plant {label}: O / nominal O', 1.5)]
    for name, p in setpoints.items():
        where = f'held {name} ({", ".join(f"{v * 1e3:g}" for v in p)}) mm'
        g += [(f'hold_{name}_offset_measured_mm', f'tip offset 3 mm, {where}: measured offset (mm)', 0.3),
              (f'hold_{name}_offset_true_mm', f'tip offset 3 mm, {where}: true-tip offset (mm)', None),
              (f'hold_{name}_distance_measured_mm', f'tip offset 3 mm, {where}: mean distance measured-ref (mm)',
               None),
              (f'hold_{name}_nominal_offset_mm', f'nominal plant, {where}: measured offset (mm)', None)]
    return g


def cells_of(results, label, hold=None):
    """{figure key: value} for one controller (label) from evaluate's rows per experiment
    ({experiment: [row]}) and the held set-point's figures; only what was measured."""
    c = {}
    rows = {exp: [r for r in rr if r['label'] == label] for exp, rr in results.items()}
    for r in rows.get('steps', []):
        c['steps_overshoot_mm'] = r.get('overshoot_mm')
        for k in ('settle_max_s', 'settle_true_max_s'):
            c[f'steps_{k}'] = NEVER if r.get(k) is None else r[k]
    for r in rows.get('fast', []):
        c[f'{r["trajectory"]}_{r["speed_mps"]:g}_mm'] = r['mean_error_mm']
    letters = {r['trajectory']: r['mean_error_mm'] for r in rows.get('letters', [])}
    if letters:
        c['letters_avg_mm'] = sum(letters.values()) / len(letters)
    for r in rows.get('plants', []):
        c[f'plant_{r["plant_change"]}_O_mm'] = r['mean_error_mm']
        if r['plant_change'] != 'nominal':
            c[f'plant_{r["plant_change"]}_ratio'] = r.get('ratio_mean_error')
    c.update(hold or {})
    return c


def plant_changes_of(results):
    """(name, label) of the plant changes in the plants experiment's rows, in order."""
    return list(dict.fromkeys((r['plant_change'], r['plant_label']) for rr in results for r in rr.get('plants', [])))


def number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def mean_of(values):
    """The mean over seeds; 'never' if any is 'never'; None if any is missing."""
    if any(v == NEVER for v in values):
        return NEVER
    if not values or not all(number(v) for v in values):
        return None
    return sum(values) / len(values)


def verdict(values, limit):
    """'met' (every seed), 'k/n seeds', 'not met'; '' without a goal, 'FAIL' if a seed is missing."""
    if limit is None:
        return ''
    if not values or any(v is None for v in values):
        return 'FAIL'
    ok = sum(1 for v in values if number(v) and v <= limit)
    return 'met' if ok == len(values) else 'not met' if ok == 0 else f'{ok}/{len(values)} seeds'


def fmt(v):
    if v is None:
        return 'FAIL'
    if isinstance(v, str):
        return v
    return f'{v:.2f}'


def table_rows(per_seed, seeds, goals):
    """[[figure, seed..., mean, goal, verdict]] for one variant and controller."""
    out = []
    for key, label, limit in goals:
        vals = [per_seed.get(s, {}).get(key) for s in seeds]
        if all(v is None for v in vals) and not any(key in per_seed.get(s, {}) for s in seeds):
            continue           # not measured in this run (e.g. --quick)
        out.append([label] + [fmt(v) for v in vals] + [fmt(mean_of(vals)) if len(seeds) > 1 else '',
                                                      '' if limit is None else f'<= {limit:g}',
                                                      verdict(vals, limit)])
    if len(seeds) == 1:
        out = [r[:2] + r[3:] for r in out]
    return out


def heads(seeds):
    return ['figure'] + [f'seed {s}' for s in seeds] + (['mean'] if len(seeds) > 1 else []) + ['goal', '']


def lines_of(rows, seeds, markdown=False):
    h = heads(seeds)
    if markdown:
        return (['| ' + ' | '.join(h) + ' |', '|---|' + '---:|' * (len(h) - 3) + '---|---|']
                + ['| ' + ' | '.join(r) + ' |' for r in rows])
    w = [max(len(x) for x in col) for col in zip(h, *rows)]
    line = lambda cells: '  '.join(c.ljust(n) if i in (0, len(h) - 1) else c.rjust(n)
                                   for i, (c, n) in enumerate(zip(cells, w))).rstrip()
    return [line(h)] + [line(r) for r in rows]


def parse_variant(text):
    """'kf=offset_free=kalman,horizon=20' -> ('kf', ['offset_free=kalman', 'horizon=20']); 'base=' -> ('base', [])."""
    name, eq, rest = text.partition('=')
    name = name.strip()
    if not eq or not re.fullmatch(r'[A-Za-z0-9_.-]+', name):
        raise ValueError(f'--variant {text!r}: expected NAME=[KEY=VALUE[,KEY=VALUE...]], e.g. base= or '
                         f'kf=offset_free=kalman')
    sets = [s.strip() for s in re.split(r',(?=\s*[A-Za-z_][\w.]*\s*=)', rest) if s.strip()]
    bad = [s for s in sets if '=' not in s]
    if bad:
        raise ValueError(f'--variant {name}: {bad[0]!r} is not KEY=VALUE')
    return name, sets


# ---- measuring ------------------------------------------------------------------------------
def run_evaluate(argv, log):
    """evaluate_cli.main(argv) in-process with its output into log; (exit code, rows or None)."""
    from dkmpc_controller import evaluate_cli
    out = Path(argv[argv.index('--out') + 1])
    shutil.rmtree(out, ignore_errors=True)
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, 'w') as fh, contextlib.redirect_stdout(fh), contextlib.redirect_stderr(fh):
        print('$ evaluate ' + ' '.join(argv), flush=True)
        try:
            rc = evaluate_cli.main(argv)
        except SystemExit as e:          # evaluate's argument and settings errors
            print(e, flush=True)
            rc = e.code if isinstance(e.code, int) else 2
    if rc != 0:
        tail = [ln for ln in log.read_text().splitlines()[1:] if ln.strip()][-2:]
        raise RuntimeError(f'evaluate exit {rc}: ' + ' | '.join(tail) + f' (log {log})')
    return json.loads((out / 'results.json').read_text())


def hold_figures(model, model_path, sets, config, seed, sim_overrides, setpoint, hold_s=HOLD_S):
    """The held set-point on a plant with sim_overrides: {measured offset, true-tip offset, mean
    measured distance} in mm over the last WINDOW_S s of hold_s (module docstring)."""
    import numpy as np

    from chordata_sim.config import SimConfig
    from dkmpc_controller import evaluate_cli
    from dkmpc_controller.closed_loop_in_process import run_in_process
    cfg, lead, _, _ = evaluate_cli.controller_config(config, evaluate_cli.parse_sets(sets), model_path)
    p = np.array(setpoint, dtype=float)
    res = run_in_process(model, (np.array([0.0, hold_s]), np.stack([p, p])), cfg, seed=seed, settle_s=0.0,
                         reference_lead_s=lead, sim_config=SimConfig().with_overrides(sim_overrides))
    w = res.t >= hold_s - WINDOW_S
    return {'offset_measured_mm': float(np.linalg.norm(res.tip[w].mean(axis=0) - p) * 1e3),
            'offset_true_mm': float(np.linalg.norm(res.true_tip[w].mean(axis=0) - p) * 1e3),
            'distance_measured_mm': float(np.mean(np.linalg.norm(res.tip[w] - p, axis=1)) * 1e3),
            'mean_error_vector_mm': ((res.tip[w].mean(axis=0) - p) * 1e3).round(4).tolist(),
            'samples': int(w.sum())}


def measure(variant, sets, models, seed, ctx):
    """{'results': {experiment: rows}, 'hold': {label: {set-point: {'tip_offset', 'nominal'}}},
    'failed': {what: error}} for one seed."""
    from dkmpc_controller.plant_changes import TIP_OFFSET_M
    from dkmpc_model.models.koopman_model import load_model
    d = ctx['out'] / variant / f'seed{seed}'
    got = {'results': {}, 'hold': {}, 'failed': {}}
    common = [a for p, _ in models for a in ('--model', str(p))] + [a for s in sets for a in ('--set', s)] \
        + (['--config', ctx['config']] if ctx['config'] else []) + ['--seed', str(seed), '--no-plots']
    for exp, opts in ctx['experiments'].items():
        t0 = time.monotonic()
        try:
            got['results'][exp] = run_evaluate(common + opts + ['--out', str(d / exp)], d / f'{exp}.log')
            print(f'    {variant} seed {seed} {exp}: ' + ', '.join(
                f'{r["label"]} {r.get("plant_change", r["trajectory"])} {r["mean_error_mm"]:.2f}'
                for r in got['results'][exp]) + f' mm ({time.monotonic() - t0:.0f} s)', flush=True)
        except Exception as e:   # noqa: BLE001 - a failed experiment is reported, the bench goes on
            got['failed'][exp] = str(e)
            print(f'!!! {variant} seed {seed} {exp}: {e}', flush=True)
    for path, label in models:
        t0 = time.monotonic()
        try:
            m = load_model(str(path))
            for name, p in ctx['setpoints'].items():
                args = (m, path, sets, ctx['config'], seed)
                biased = hold_figures(*args, {'tracker.bias_m': list(TIP_OFFSET_M)}, p, ctx['hold_s'])
                nominal = hold_figures(*args, {}, p, ctx['hold_s'])
                got['hold'].setdefault(label, {})[name] = {'setpoint_m': list(p), 'tip_offset': biased,
                                                           'nominal': nominal}
                print(f'    {variant} seed {seed} hold {name} {label}: measured offset {biased["offset_measured_mm"]:.2f}'
                      f' mm, true tip {biased["offset_true_mm"]:.2f} mm, nominal {nominal["offset_measured_mm"]:.2f} mm '
                      f'({time.monotonic() - t0:.0f} s)', flush=True)
        except Exception as e:   # noqa: BLE001
            got['failed'][f'hold {label}'] = str(e)
            print(f'!!! {variant} seed {seed} hold {label}: {e}', flush=True)
    return got


def hold_cells(h):
    """The held set-points' figures ({name: {'tip_offset', 'nominal'}}) as table cells."""
    c = {}
    for name, f in (h or {}).items():
        c.update({f'hold_{name}_offset_measured_mm': f['tip_offset']['offset_measured_mm'],
                  f'hold_{name}_offset_true_mm': f['tip_offset']['offset_true_mm'],
                  f'hold_{name}_distance_measured_mm': f['tip_offset']['distance_measured_mm'],
                  f'hold_{name}_nominal_offset_mm': f['nominal']['offset_measured_mm']})
    return c


def model_labels(paths):
    """[(path, label)] with evaluate's labels (DK-MPC, K-MPC; the model id when two share a kind)."""
    from dkmpc_controller.evaluate_cli import CONTROLLER
    from dkmpc_model.models.koopman_model import load_model
    kinds = [(p, load_model(str(p))) for p in paths]
    out = []
    for p, m in kinds:
        base = CONTROLLER.get(m.kind, m.kind)
        out.append((p, base if sum(CONTROLLER.get(x.kind) == base for _, x in kinds) == 1 else f'{base} {m.model_id}'))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog='./dkmpc bench offset_free', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--variant', action='append', default=[], metavar='NAME=[KEY=VALUE,...]',
                    help="a controller variant: a name and evaluate --set overrides (repeat; default 'base=', "
                    'the shipped config)')
    ap.add_argument('--model', action='append', default=[], metavar='M',
                    help=f'model artifact (repeat; default {DEFAULT_MODELS[0]} and {DEFAULT_MODELS[1]} under the '
                    'repository root)')
    ap.add_argument('--seeds', default=None, help='simulator seeds, comma list (default 0,1; --quick 0)')
    ap.add_argument('--config', default=None, help="an mpc parameter file for every variant (evaluate's --config)")
    ap.add_argument('--setpoint', action='append', default=[], metavar='X,Y,Z',
                    help='hold this set-point (m) instead of the built-in ones (repeat for several; default '
                    + ' and '.join(','.join(f'{v:g}' for v in p) for p in SETPOINTS.values()) + ')')
    ap.add_argument('--hold-s', type=float, default=HOLD_S, help=f's the set-point is held (default {HOLD_S:g}; '
                    f'the figures are over the last {WINDOW_S:g} s)')
    ap.add_argument('--quick', action='store_true', help='one seed, fewer trajectories: checks the bench works')
    ap.add_argument('--out', type=Path, default=None,
                    help='default runs/bench_offset_free (--quick: runs/bench_offset_free/quick)')
    args = ap.parse_args(argv)
    t_start = time.monotonic()
    try:
        variants = [parse_variant(v) for v in (args.variant or ['base='])]
    except ValueError as e:
        ap.error(str(e))
    if len({n for n, _ in variants}) != len(variants):
        ap.error('--variant: two variants share a name')
    paths = [Path(p) for p in args.model] or [ROOT / p for p in DEFAULT_MODELS]
    missing = [p for p in paths if not p.exists()]
    if missing:
        print(f'bench offset_free: no model at {", ".join(map(str, missing))}' +
              ('; the default models are made by `./dkmpc demo` (its steps 1-2: the dataset, then '
               'training both into runs/cache/seed0-n45607/)' if not args.model else ''), file=sys.stderr)
        return 2
    setpoints = dict(SETPOINTS) if not args.setpoint else {}
    for k, text in enumerate(args.setpoint, 1):
        try:
            p = tuple(float(v) for v in text.split(','))
        except ValueError:
            p = ()
        if len(p) != 3:
            ap.error(f'--setpoint {text!r}: expected X,Y,Z in m')
        setpoints[f'sp{k}'] = p
    if args.hold_s <= WINDOW_S:
        ap.error(f'--hold-s must exceed the {WINDOW_S:g} s window')
    seeds = [int(s) for s in (args.seeds or ('0' if args.quick else ','.join(map(str, SEEDS)))).split(',') if s.strip()]
    out = args.out or ROOT / 'runs' / 'bench_offset_free' / ('quick' if args.quick else '')
    ctx = dict(out=out, config=args.config, experiments=QUICK_EXPERIMENTS if args.quick else EXPERIMENTS,
               setpoints=setpoints, hold_s=args.hold_s)
    models = model_labels(paths)
    report = {'title': "Issue 21's goals" + (' (--quick: fewer trajectories, one seed; not figures to quote)'
                                             if args.quick else ''),
              'models': {label: str(p) for p, label in models}, 'seeds': seeds, 'quick': args.quick,
              'config': args.config, 'experiments': ctx['experiments'],
              'setpoints_m': {k: list(p) for k, p in setpoints.items()}, 'hold_s': args.hold_s, 'window_s': WINDOW_S, 'variants': []}
    text, md = [], [f'# {report["title"]}', '',
                    'Models: ' + ', '.join(f'{label} `{p}`' for p, label in models) + f'; simulator seeds {seeds}. '
                    "'met': every seed meets the goal. Held set-points: module docstring of "
                    'benchmarks/bench_offset_free.py.', '']
    for name, sets in variants:
        print(f'=== variant {name}: ' + (' '.join(f'--set {s}' for s in sets) or 'the shipped config'), flush=True)
        runs = {s: measure(name, sets, models, s, ctx) for s in seeds}
        entry = {'name': name, 'sets': sets, 'controllers': {},
                 'failed': {s: r['failed'] for s, r in runs.items() if r['failed']}}
        goals = goals_for(plant_changes_of([r['results'] for r in runs.values()]), setpoints)
        for _, label in models:
            per_seed = {s: cells_of(r['results'], label, hold_cells(r['hold'].get(label))) for s, r in runs.items()}
            rows = table_rows(per_seed, seeds, goals)
            entry['controllers'][label] = {
                'per_seed': per_seed, 'table': [dict(zip(heads(seeds), r)) for r in rows],
                'hold': {s: r['hold'].get(label) for s, r in runs.items()}}
            title = f'variant {name} ({" ".join(sets) or "shipped config"}), {label}'
            text += ['', title] + lines_of(rows, seeds)
            md += [f'## {title}', '', *lines_of(rows, seeds, markdown=True), '']
        report['variants'].append(entry)
        if entry['failed']:
            text.append(f'FAILED in variant {name}: {entry["failed"]}')
            md += [f'Failed: {entry["failed"]}', '']
    print('\n'.join(text))
    report['seconds'] = time.monotonic() - t_start
    out.mkdir(parents=True, exist_ok=True)
    (out / 'results.json').write_text(json.dumps(report, indent=1))
    (out / 'results.md').write_text('\n'.join(md))
    print(f'\nwrote {out / "results.json"} and results.md ({report["seconds"]:.0f} s)')
    return 1 if any(v['failed'] for v in report['variants']) else 0


if __name__ == '__main__':
    sys.exit(main())
