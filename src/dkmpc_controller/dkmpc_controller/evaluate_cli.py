"""`ros2 run dkmpc_controller evaluate`: the paper's tracking experiments (Table I) on the simulator.

    evaluate --model runs/dkmpc.npz --model runs/kmpc.npz --trajectory O,T,H,U --out results/

In-process by default (the chordata_sim core stepped directly: fast, seeded); with --graph the
same experiment runs through the real nodes (chordata_sim sim, reference, mpc) as processes over
DDS on loopback.  Prints Table I (mean error, mm) and a detail table (RMSE, p95, max, step time),
writes OUT/results.json (one row per model and trajectory) and OUT/<trajectory>.png plots like
the paper's Fig. 7-8 (reference vs actual, error over time).

    evaluate --model runs/dkmpc.npz --model runs/kmpc.npz --plant-changes --out results/plants/

runs the built-in list of plant changes (plant_changes.py: payload, stiffness, damping, valves,
latency, tip offset, and the nominal plant) on "O", the circle at 0.05 m/s and the 60 mm steps,
without retraining, and prints one table against the nominal plant.
"""
import os

# One BLAS thread: the per-step products are small, and a multi-threaded OpenBLAS on a busy
# machine turned the H=30 step p50 from 0.7 ms into 9 ms (README, "Step time").  Set before numpy.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from . import plant_changes

CONTROLLER = {'deep': 'DK-MPC', 'rbf': 'K-MPC'}


def default_config_path():
    try:
        from ament_index_python.packages import get_package_share_directory
        p = Path(get_package_share_directory('dkmpc_controller')) / 'config' / 'mpc.yaml'
        return p if p.exists() else None
    except Exception:  # noqa: BLE001 - not installed: the MPCNodeSettings defaults
        return None


def parse_sets(items):
    """['KEY=VALUE', ...] -> {KEY: 'VALUE'} (the text, as the node's -p KEY:=VALUE takes it)."""
    out = {}
    for item in items:
        if '=' not in item:
            raise SystemExit(f'evaluate: --set expects KEY=VALUE, got {item!r}')
        k, v = item.split('=', 1)
        out[k.strip()] = v.strip()
    return out


def load_settings(config, sets, model_path):
    """The mpc node's settings as it would load them: config/mpc.yaml, then --config, then --set.

    Returns (MPCNodeSettings, the parameter files in order)."""
    import yaml

    from dkmpc_common.params_files import from_params_files
    from dkmpc_common.settings import SettingsError

    from .settings import MPCNodeSettings
    files = [f for f in (default_config_path(), config) if f is not None]
    try:
        values = {k: yaml.safe_load(v) for k, v in sets.items()}
        return from_params_files(MPCNodeSettings, files, 'mpc', dict(values, model=str(model_path)),
                                 where='evaluate: controller settings'), files
    except (SettingsError, yaml.YAMLError) as e:
        raise SystemExit(str(e)) from None


def controller_config(config, sets, model_path, graph=False):
    """(MPCConfig, reference_lead_s, MPCNodeSettings, parameter files) as evaluate runs them: in-process
    without a wall-clock cut-off (time_limit_s 0, unless --set names it), so a seed gives one result."""
    settings, param_files = load_settings(config, sets, model_path)
    cfg = settings.mpc_config()
    if not graph and 'time_limit_s' not in sets:
        cfg.time_limit_s = 0.0
    return cfg, settings.reference_lead_s, settings, param_files


def parse_trajectories(text):
    out = [t.strip() for t in text.split(',') if t.strip()]
    if not out:
        raise SystemExit('evaluate: --trajectory needs at least one of O,T,H,U,targets or a .csv path')
    return out


def print_tables(rows, trajs, out=None):
    out = out or sys.stdout
    models = list(dict.fromkeys(r['label'] for r in rows))
    by = {(r['label'], r['trajectory']): r for r in rows}
    w = max(12, *(len(m) for m in models)) + 2
    print('\nTable I: mean tracking error (mm): mean Euclidean distance tip-reference over the run', file=out)
    print('Controller'.ljust(w) + ''.join(f'{t:>10}' for t in trajs) + f'{"Avg.":>10}', file=out)
    for m in models:
        vals = [by[(m, t)]['mean_error_mm'] for t in trajs if (m, t) in by]
        print(m.ljust(w) + ''.join(f'{by[(m, t)]["mean_error_mm"]:>10.2f}' if (m, t) in by else f'{"-":>10}'
                                   for t in trajs) + f'{np.mean(vals):>10.2f}', file=out)
    print('\nDetail (mm; step = state, estimate, target, QP, clip, us; cmd/s: commands per second of the '
          "path's time)", file=out)
    print('Controller'.ljust(w) + f'{"traj":>10}{"mean":>8}{"rmse":>8}{"p95":>8}{"max":>8}'
          f'{"step p50":>10}{"step p99":>10}{"fallbk":>8}{"cmd/s":>7}', file=out)
    for r in rows:
        rate = r.get('commands_per_s')
        print(r['label'].ljust(w) + f'{r["trajectory"]:>10}{r["mean_error_mm"]:>8.2f}{r["rmse_mm"]:>8.2f}'
              f'{r["p95_error_mm"]:>8.2f}{r["max_error_mm"]:>8.2f}{r["step_p50_us"]:>10.0f}'
              f'{r["step_p99_us"]:>10.0f}{r.get("fallbacks", 0):>8d}'
              + (f'{rate:>7.1f}' if rate is not None else f'{"-":>7}'), file=out)
    stepped = [r for r in rows if r.get('steps')]
    if stepped:
        print('\nSteps (overshoot past each new set-point along the step, mm; rise to 90 %, settle into 1 mm of '
              'the measured / true tip until the controller sees the next step, s)', file=out)
        print('Controller'.ljust(w) + f'{"traj":>10}{"steps":>7}{"overshoot":>11}{"max":>8}{"rise":>8}'
              f'{"settle":>8}{"max":>8}{"true":>8}{"max":>8}', file=out)
        f = lambda v, p=2: f'{v:.{p}f}' if v is not None else 'never'
        for r in stepped:
            print(r['label'].ljust(w) + f'{r["trajectory"]:>10}{r["steps"]:>7}{f(r["overshoot_mm"]):>11}'
                  f'{f(r["overshoot_max_mm"]):>8}{f(r["rise_s"]):>8}{f(r["settle_s"]):>8}{f(r["settle_max_s"]):>8}'
                  + (f'{"-":>8}{"-":>8}' if r.get('mode') == 'graph' else     # no true tip over DDS
                     f'{f(r.get("settle_true_s")):>8}{f(r.get("settle_true_max_s")):>8}'), file=out)


def plot_trajectory(path, traj_name, runs, plane='xy'):
    """runs: list of (label, ClosedLoopResult-like with t, tip, ref, error) -> one PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    i, j = {'xy': (0, 1), 'xz': (0, 2), 'yz': (1, 2)}.get(plane, (0, 1))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ref = runs[0][1].ref * 1e3
    for label, r in runs:
        a1.plot(r.tip[:, i] * 1e3, r.tip[:, j] * 1e3, lw=1, label=label)
        a2.plot(r.t, r.error * 1e3, lw=1, label=f'{label} (mean {np.mean(r.error) * 1e3:.2f} mm)')
    a1.plot(ref[:, i], ref[:, j], color='tab:purple', lw=1.5, ls='--', label='reference', zorder=5)
    a1.set_xlabel(f'{"xyz"[i]} (mm)')
    a1.set_ylabel(f'{"xyz"[j]} (mm)')
    a1.set_aspect('equal', adjustable='datalim')
    a1.set_title(f'"{traj_name}": reference vs actual')
    a1.legend(fontsize=8)
    a2.set_xlabel('time (s)')
    a2.set_ylabel('error (mm)')
    a2.set_title('tracking error')
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def row_for(model, model_path, label, traj_name, res, cfg, lead, seed, mode, **extra):
    m = {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in res.metrics().items()}
    return dict(model=str(model_path), model_id=model.model_id, kind=model.kind, label=label,
                trajectory=traj_name, mode=mode, seed=seed, reference_lead_s=lead, config=cfg.to_dict(),
                **extra, **m)


def trajectory_stem(name):
    return Path(name).stem if name.endswith('.csv') else name


def trajectory_options(name, speed, step_size):
    """make_trajectory's options (also the reference node's parameters) for --speed / --step-size."""
    if name == 'steps':
        return {} if step_size is None else {'size': float(step_size)}
    if name in ('O', 'T', 'H', 'U', 'circle', 'figure8') and speed is not None:
        return {'speed': float(speed)}
    return {}


def sim_config_for(sim_sets):
    """SimConfig with --sim-set overrides (values as YAML), or None for the defaults."""
    if not sim_sets:
        return None
    import yaml

    from chordata_sim.config import SimConfig
    return SimConfig().with_overrides({k: yaml.safe_load(v) for k, v in sim_sets.items()})


def sim_period(sim_config):
    """The tracker's period of the simulator (the control period), s."""
    from chordata_sim.config import SimConfig
    return 1.0 / (sim_config or SimConfig()).tracker.rate_hz


def write_series(path, res):
    """One run as CSV: t (s from the path's start), measured tip and reference (m)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data = np.column_stack([res.t, res.tip, res.ref])
    np.savetxt(path, data, delimiter=',', header='t,x,y,z,x_ref,y_ref,z_ref', comments='', fmt='%.9g')


def main(argv=None):
    ap = argparse.ArgumentParser(prog='evaluate', description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--model', action='append', required=True, metavar='M',
                    help='model artifact (.npz); repeat for several (e.g. DK-MPC and K-MPC)')
    ap.add_argument('--trajectory', default=None, help='comma list of O,T,H,U,targets,circle,figure8,steps '
                    'or CSV paths (default O,T,H,U; with --plant-changes: O, circle at 0.05 m/s, steps 0.06 m)')
    ap.add_argument('--speed', type=float, default=None, metavar='V',
                    help='letters, circle and figure8 at V m/s along the path (default: 25 s per figure)')
    ap.add_argument('--step-size', type=float, default=None, metavar='M',
                    help='steps: the side of the square, m (default 0.06)')
    ap.add_argument('--sim-set', action='append', default=[], metavar='SECTION.NAME=VALUE',
                    help='evaluate on a changed plant without retraining, e.g. --sim-set arm.payload_kg=0.2 '
                    '(any simulator parameter)')
    ap.add_argument('--plant', default='pcc', choices=('pcc', 'rod'), help='the simulator\'s mechanics: pcc '
                    '(default) or rod (a Cosserat rod in PyElastica: the same pneumatics and tracker)')
    ap.add_argument('--plant-changes', nargs='?', const='all', default=None, metavar='NAMES',
                    help='run the built-in plant changes without retraining (all, or a comma list of '
                    + ', '.join(c.name for c in plant_changes.PLANT_CHANGES) + '; the nominal plant always) '
                    'and print one table against the nominal plant; on top of any --sim-set')
    ap.add_argument('--out', default=None, metavar='DIR', help='write results.json, plots and each run\'s time '
                    'series (series/<controller>_<trajectory>.csv: t,x,y,z,x_ref,y_ref,z_ref in s and m) here')
    ap.add_argument('--seed', type=int, default=0, help='simulator seed (default 0)')
    ap.add_argument('--config', default=None, help='controller settings: an mpc parameter file, on top of the '
                    'installed config/mpc.yaml (as a second --params-file would be)')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override one controller setting, e.g. --set horizon=30 --set offset_free=none')
    ap.add_argument('--settle', type=float, default=3.0, help='s holding the first point before the path')
    ap.add_argument('--graph', action='store_true', help='run through the real nodes over DDS instead')
    ap.add_argument('--real-time-factor', type=float, default=1.0, metavar='N',
                    help='--graph: the simulator runs N times faster than real time and publishes /clock; the '
                    'mpc and the reference run on it (use_sim_time); the run costs 1/N of the time')
    ap.add_argument('--no-plots', action='store_true')
    args = ap.parse_args(argv)

    from dkmpc_model.models.koopman_model import load_model
    from dkmpc_model.models.model_file import ModelFileError

    if args.real_time_factor != 1.0 and (not args.graph or not 1.0 <= args.real_time_factor <= 100.0):
        print('evaluate: --real-time-factor N needs --graph and 1 <= N <= 100', file=sys.stderr)
        return 2
    sets = parse_sets(args.set)
    cfg, lead, _, param_files = controller_config(args.config, sets, args.model[0], args.graph)
    sim_sets = parse_sets(args.sim_set)
    try:
        sim_config = sim_config_for(sim_sets)
    except ValueError as e:
        print(f'evaluate: --sim-set: {e}', file=sys.stderr)
        return 2
    if args.plant_changes is not None:
        if args.graph:
            print('evaluate: --plant-changes runs in-process only (seeded, reproducible); drop --graph',
                  file=sys.stderr)
            return 2
        try:
            changes = plant_changes.select(args.plant_changes)
        except ValueError as e:
            print(f'evaluate: --plant-changes: {e}', file=sys.stderr)
            return 2
        if args.trajectory is None and (args.speed is not None or args.step_size is not None):
            print('evaluate: --plant-changes runs O, the circle at 0.05 m/s and the 0.06 m steps; to change '
                  'their speed or size name them: --trajectory circle --speed V', file=sys.stderr)
            return 2
        plan = [(name, dict(shape)) for name, shape in plant_changes.TRAJECTORIES] if args.trajectory is None else \
            [(t, trajectory_options(t, args.speed, args.step_size)) for t in parse_trajectories(args.trajectory)]
    else:
        plan = [(t, trajectory_options(t, args.speed, args.step_size))
                for t in parse_trajectories(args.trajectory or 'O,T,H,U')]
    models = []
    for path in args.model:
        try:
            models.append((path, load_model(path)))
        except ModelFileError as e:
            print(f'evaluate: --model {path}: {e}', file=sys.stderr)
            return 2
    labels = {}
    for path, m in models:
        base = CONTROLLER.get(m.kind, m.kind)
        labels[path] = base if sum(CONTROLLER.get(x.kind) == base for _, x in models) == 1 else \
            f'{base} {m.model_id}'
    ctx = dict(models=models, labels=labels, cfg=cfg, lead=lead, seed=args.seed, settle=args.settle,
               graph=args.graph, param_files=param_files, sets=sets, sim_sets=sim_sets,
               real_time_factor=args.real_time_factor, plant=args.plant)
    if args.plant_changes is not None:
        return plant_changes.run(changes, plan, sim_config, ctx, args.out, args.no_plots)
    try:
        rows, runs = run_plan(plan, sim_config, ctx, speed_mps=args.speed, sim_set=sim_sets or None)
    except ValueError as e:
        print(f'evaluate: {e}', file=sys.stderr)
        return 2
    print_tables(rows, [t for t, _ in plan])
    if args.out:
        out = Path(args.out)
        write_outputs(out, rows, runs, args.no_plots)
        print(f'\nwrote {out / "results.json"}, series/' + ('' if args.no_plots else ' and plots'), file=sys.stderr)
    return 0


def run_plan(plan, sim_config, ctx, **extra):
    """Every (trajectory, options) of plan with every model on one plant -> (rows, {trajectory: [(label,
    result)]}).  Rows carry extra's fields; without speed_mps there, each trajectory's own speed_mps and
    step_size_m (from its options).  ValueError ('--trajectory NAME: ...') for one make_trajectory refuses."""
    from .closed_loop_in_process import run_in_process
    from .trajectories import make_trajectory
    rows, runs = [], {}
    plant = ctx.get('plant', 'pcc')
    for traj_name, shape in plan:
        try:
            traj = make_trajectory(traj_name, **shape)
        except ValueError as e:
            raise ValueError(f'--trajectory {traj_name}: {e}') from None
        for path, m in ctx['models']:
            label = ctx['labels'][path]
            t0 = time.perf_counter()
            if ctx['graph']:
                from .closed_loop_over_dds import run_over_dds
                res = run_over_dds(path, m, traj_name, ctx['param_files'], ctx['sets'], ctx['seed'], ctx['settle'],
                                   reference_params=shape, sim_params=dict(ctx['sim_sets'], plant=plant),
                                   real_time_factor=ctx.get('real_time_factor', 1.0),
                                   # the node's horizon over the tracker's period, as in-process
                                   preview_s=ctx['cfg'].horizon * sim_period(sim_config) + ctx['lead'])
            else:
                res = run_in_process(m, traj, ctx['cfg'], seed=ctx['seed'], settle_s=ctx['settle'],
                                     reference_lead_s=ctx['lead'], sim_config=sim_config, plant=plant)
            fields = extra if 'speed_mps' in extra else dict(extra, speed_mps=shape.get('speed'),
                                                              step_size_m=shape.get('size'))
            rows.append(row_for(m, path, label, traj_name, res, ctx['cfg'], ctx['lead'], ctx['seed'],
                                'graph' if ctx['graph'] else 'in-process', plant=plant, **fields))
            runs.setdefault(traj_name, []).append((label, res))
            print(f'{label} on {traj_name}: mean {mean_text(rows[-1]["mean_error_mm"])} '
                  f'({time.perf_counter() - t0:.1f} s)', file=sys.stderr)
    return rows, runs


def mean_text(mean_mm):
    """A row's mean error for the log; None where it was not finite (row_for: the tip went NaN)."""
    if mean_mm is None:
        return 'not finite: the simulated arm diverged (the loop went unstable)'
    return f'{mean_mm:.2f} mm'


def write_outputs(out, rows, runs, no_plots):
    """OUT/results.json, OUT/series/<controller>_<trajectory>.csv and (unless no_plots) OUT/<trajectory>.png."""
    out.mkdir(parents=True, exist_ok=True)
    (out / 'results.json').write_text(json.dumps(rows, indent=1))
    write_runs(out, runs, no_plots)


def write_runs(out, runs, no_plots):
    for traj_name, rr in runs.items():
        for label, res in rr:
            write_series(out / 'series' / f'{label.replace(" ", "_")}_{trajectory_stem(traj_name)}.csv', res)
    if not no_plots:
        out.mkdir(parents=True, exist_ok=True)
        for traj_name, rr in runs.items():
            plot_trajectory(out / f'{trajectory_stem(traj_name)}.png', traj_name, rr)


if __name__ == '__main__':
    sys.exit(main())
