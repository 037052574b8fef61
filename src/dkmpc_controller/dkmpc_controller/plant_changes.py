"""`evaluate --plant-changes`: the same models on changed simulators, without retraining (issue 21).

    for change in select('all'):                  # nominal first, then the changes below
        sim_config = change.config(SimConfig())   # the base with the change's overrides
    lines = table_lines(rows)                     # rows: evaluate's, with plant_change set

Each change is a named set of simulator overrides (SimConfig.with_overrides, the --sim-set
mechanism), computed from the base configuration (the defaults, or the defaults with evaluate's
--sim-set), so "+25 %" means 1.25x the base value.  The tip offset is lateral (x): the reachable
set is a thin bowl (chordata_sim README, "Workspace"), so an offset along z would ask for a true
tip off the bowl, which no controller can reach.  No simulator import here (the controller's
layer); the caller passes the base SimConfig in.
"""
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

TIP_OFFSET_M = (0.003, 0.0, 0.0)        # the calibration error of the tip offset change, m


def _scaled(values, factor):
    """factor * values, rounded to 12 digits (0.12 * 1.5 = 0.18, not 0.18000000000000002)."""
    if isinstance(values, (list, tuple)):
        return [round(float(v) * factor, 12) for v in values]
    return round(float(values) * factor, 12)


@dataclass(frozen=True)
class PlantChange:
    name: str                            # the key (--plant-changes NAME,...)
    label: str                           # the table's row
    overrides: Callable                  # base SimConfig -> {'section.name': value}

    def config(self, base):
        """The changed SimConfig: base with this change's overrides (validated)."""
        return base.with_overrides(self.overrides(base))


PLANT_CHANGES = (
    PlantChange('nominal', 'nominal', lambda c: {}),
    PlantChange('payload', 'payload 0.2 kg', lambda c: {'arm.payload_kg': 0.2}),
    PlantChange('stiffness', 'bending stiffness +25 %',
                lambda c: {'arm.bending_stiffness_nm_per_rad': _scaled(c.arm.bending_stiffness_nm_per_rad, 1.25)}),
    PlantChange('damping', 'damping ratio halved', lambda c: {'arm.damping_ratio': _scaled(c.arm.damping_ratio, 0.5)}),
    PlantChange('valves', 'valves 50 % slower',
                lambda c: {'pneumatics.tau_fill_s': _scaled(c.pneumatics.tau_fill_s, 1.5),
                           'pneumatics.tau_vent_s': _scaled(c.pneumatics.tau_vent_s, 1.5)}),
    PlantChange('latency', 'latency 80 ms + dead time 40 ms',
                lambda c: {'tracker.latency_s': 0.08, 'pneumatics.dead_time_s': 0.04}),
    PlantChange('tip_offset', 'tip offset 3 mm (x)', lambda c: {'tracker.bias_m': list(TIP_OFFSET_M)}),
    # a starved tracker driver or host: poses late and in bursts (tracker.stall_*; the observer's gain
    # after a gap, docs/results.md "The observer after a gap")
    PlantChange('stalls', 'tracker stalls (30 % of frames, up to 4 frames late)',
                lambda c: {'tracker.stall_rate': 0.3, 'tracker.stall_max_frames': 4}),
)
BY_NAME = {c.name: c for c in PLANT_CHANGES}

# (trajectory, make_trajectory options) run on every plant unless evaluate's --trajectory names others
TRAJECTORIES: tuple[tuple[str, dict[str, float]], ...] = (('O', {}), ('circle', {'speed': 0.05}), ('steps', {'size': 0.06}))


def select(text):
    """'all' (or '') -> every change; 'payload,valves' -> those, the nominal plant always first.
    ValueError naming the known changes for an unknown name."""
    names = [n.strip() for n in (text or 'all').split(',') if n.strip()]
    if names in ([], ['all']):
        return list(PLANT_CHANGES)
    unknown = [n for n in names if n not in BY_NAME]
    if unknown:
        raise ValueError(f'unknown plant change(s) {", ".join(unknown)}; known: all, {", ".join(BY_NAME)}')
    return [BY_NAME['nominal']] + [BY_NAME[n] for n in dict.fromkeys(names) if n != 'nominal']


def column_key(row):
    """The column a row fills: its trajectory, with the speed or step size when one was given."""
    t = Path(row['trajectory']).stem if row['trajectory'].endswith('.csv') else row['trajectory']
    if row.get('step_size_m') is not None:
        return f'{t} {row["step_size_m"] * 1e3:g}mm'
    if row.get('speed_mps') is not None:
        return f'{t} {row["speed_mps"]:g}'
    return t


def add_ratios(rows):
    """Each row's mean error (and steps overshoot) divided by its controller's nominal row on the same
    trajectory: ratio_mean_error, ratio_overshoot (None where the nominal figure is 0 or missing)."""
    nominal = {(r['label'], column_key(r)): r for r in rows if r['plant_change'] == 'nominal'}
    for r in rows:
        n = nominal.get((r['label'], column_key(r)), {})
        for key, out in (('mean_error_mm', 'ratio_mean_error'), ('overshoot_mm', 'ratio_overshoot')):
            a, b = r.get(key), n.get(key)
            if key in r:
                r[out] = a / b if isinstance(a, float) and isinstance(b, float) and b > 0 else None
    return rows


def _columns(rows):
    """[(column key, field, header)]: each trajectory's mean, a steps trajectory's overshoot too."""
    cols = []
    for key in dict.fromkeys(column_key(r) for r in rows):
        cols.append((key, 'mean_error_mm', key))
        if any(column_key(r) == key and 'overshoot_mm' in r for r in rows):
            cols.append((key, 'overshoot_mm', f'{key.split()[0]} ovs'))
    return cols


def _num(v, fmt):
    return '-' if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)


def table_lines(rows, markdown=False):
    """The plant-change table: a row per change and controller; mean errors (steps: overshoot too), mm,
    then each figure's ratio to the controller's nominal row."""
    cols = _columns(rows)
    by = {(r['plant_change'], r['label'], column_key(r)): r for r in rows}
    heads = ['plant', 'controller'] + [h for _, _, h in cols] + [f'{h} x' for _, _, h in cols]
    body = []
    for change in dict.fromkeys(r['plant_change'] for r in rows):
        label = next(r['plant_label'] for r in rows if r['plant_change'] == change)
        for ctrl in dict.fromkeys(r['label'] for r in rows):
            got = [by.get((change, ctrl, key), {}) for key, _, _ in cols]
            if not any(got):
                continue
            ratio = {'mean_error_mm': 'ratio_mean_error', 'overshoot_mm': 'ratio_overshoot'}
            body.append([label, ctrl] + [_num(g.get(f), '.2f') for g, (_, f, _) in zip(got, cols)]
                        + [_num(g.get(ratio[f]), '.2f') for g, (_, f, _) in zip(got, cols)])
    if markdown:
        return (['| ' + ' | '.join(heads) + ' |', '|---|---|' + '---:|' * (len(heads) - 2)]
                + ['| ' + ' | '.join(b) + ' |' for b in body])
    w = [max(len(x) for x in col) for col in zip(heads, *body)]
    line = lambda cells: '  '.join(c.ljust(n) if i < 2 else c.rjust(n) for i, (c, n) in enumerate(zip(cells, w)))
    return [line(heads)] + [line(b) for b in body]


TITLE = ('Plant changes, no retraining: mean tracking error (mm; steps: mean over the run and overshoot '
         'mean over the steps), then the ratio to the same controller on the nominal plant (x)')


def run(changes, plan, sim_config, ctx, out=None, no_plots=False):
    """Every plant change with every (trajectory, options) and model; one table against the nominal plant.
    OUT: results.json (every row, with plant_change, plant_overrides and the ratios to nominal),
    plant_changes.md (the table) and per change <change>/series/ and plots.  plan, ctx: evaluate's
    (evaluate_cli.main); sim_config: the base plant (None: the defaults).  Returns the exit code."""
    from chordata_sim.config import ConfigError, SimConfig

    from .evaluate_cli import run_plan, write_runs  # here: evaluate_cli imports this module
    base = sim_config or SimConfig()
    rows = []
    for change in changes:
        overrides = change.overrides(base)
        try:
            plant = change.config(base)
        except ConfigError as e:
            print(f'evaluate: --plant-changes {change.name}: {e}', file=sys.stderr)
            return 2
        print(f'--- plant: {change.label}' + (f' ({overrides})' if overrides else ''), file=sys.stderr)
        try:
            got, runs = run_plan(plan, plant, ctx, sim_set=ctx['sim_sets'] or None, plant_change=change.name,
                                 plant_label=change.label, plant_overrides=overrides)
        except ValueError as e:
            print(f'evaluate: {e}', file=sys.stderr)
            return 2
        rows += got
        if out:
            write_runs(Path(out) / change.name, runs, no_plots)
    add_ratios(rows)
    print(f'\n{TITLE}\n' + '\n'.join(table_lines(rows)))
    if out:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / 'results.json').write_text(json.dumps(rows, indent=1))
        (out / 'plant_changes.md').write_text('\n'.join([TITLE + '.', ''] + table_lines(rows, markdown=True)) + '\n')
        print(f'\nwrote {out / "results.json"}, plant_changes.md and <change>/series/', file=sys.stderr)
    return 0
