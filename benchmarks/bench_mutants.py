#!/usr/bin/env python3
"""Mutation check: a curated list of mutations of the cores, each must make its tests fail.

Each mutant is a textual replacement in one source file (every `old` must occur exactly once).
It is applied to a copy of that file's Python package in a temporary folder, which goes first on
PYTHONPATH (the in-process tests and the executables the graph tests start both import it from
there; the checkout is never modified), and only the tests that cover it run (pytest -x).
A mutant is killed when they fail; one that survives is printed as SURVIVED (exit status 1),
unless it is marked pending (killed by work on another branch; listed, not counted).

    ./dkmpc bench mutants             # all (about 5 minutes on 2 cores)
    ./dkmpc bench mutants --list      # names and tests only
    ./dkmpc bench mutants NAME ...    # some of them
"""
import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Mutant:
    name: str
    path: str                     # the source file, relative to ROOT
    edits: list                   # [(old, new)]: each old occurs exactly once
    tests: list                   # pytest arguments (files, ::names, -k ...)
    pending: str = ''             # why it may survive here (killed by work elsewhere)
    killed_by: str = field(default='', repr=False)


SIM, PHYS = 'src/chordata_sim/chordata_sim/', 'src/chordata_sim/test/test_sim_physics.py'
DS = 'src/dkmpc_model/dkmpc_model/dataset.py'
DS_T = 'src/dkmpc_model/test/test_data_dataset.py'
MPC, COND, SOLV = ('src/dkmpc_controller/dkmpc_controller/' + f for f in ('mpc.py', 'condense.py', 'solvers.py'))
MPC_T = 'src/dkmpc_controller/test/test_ctrl_mpc.py'
QP_T = 'src/dkmpc_controller/test/test_ctrl_qp.py'
SERIAL = 'src/chordata_driver/chordata_driver/serial_protocol.py'
VALVE_T = 'src/chordata_driver/test/test_driver_valve_core.py'
GOLDEN_T = 'src/chordata_driver/test/test_driver_golden_frames.py'

MUTANTS = [
    # -- the simulator ---------------------------------------------------------------------------
    Mutant('sim: damping ratio +30 %', SIM + 'config.py', [('        0.15, \'modal damping', '        0.195, \'modal damping')], [PHYS]),
    Mutant('sim: bending stiffness +30 %', SIM + 'config.py', [('[4.0, 2.4, 1.3]', '[5.2, 3.12, 1.69]')], [PHYS]),
    Mutant('sim: bending stiffness -30 %', SIM + 'config.py', [('[4.0, 2.4, 1.3]', '[2.8, 1.68, 0.91]')], [PHYS]),
    Mutant('sim: fill time constant +30 %', SIM + 'config.py', [('tau_fill_s: float = _p(0.12,', 'tau_fill_s: float = _p(0.156,')], [PHYS]),
    Mutant('sim: hysteresis play widths halved', SIM + 'config.py', [('[0.0, 0.5, 1.0, 1.5]', '[0.0, 0.25, 0.5, 0.75]')], [PHYS]),
    Mutant('sim: no corrector step', SIM + 'plant.py', [('self._x = xp + G1 @ (r1 - r0)', 'self._x = xp')], [PHYS]),
    Mutant('sim: tracker noise +30 %', SIM + 'config.py', [('noise_std_m: float = _p(2.5e-4,', 'noise_std_m: float = _p(3.25e-4,')], [PHYS]),
    Mutant('sim: tracker bias not applied', SIM + 'tracker.py', [('self.source() + self.bias + self.noise', 'self.source() + self.noise')], [PHYS]),
    # -- the dataset -----------------------------------------------------------------------------
    Mutant('dataset: gap boundary exclusive (1.5x is a dropout)', DS, [('gap_ok = gaps <= limit', 'gap_ok = gaps < limit')], [DS_T]),
    Mutant('dataset: alignment off by one (command <= t_{k+1})', DS, [("side = 'left' if align == 'before_next' else 'right'", "side = 'right'")], [DS_T]),
    Mutant('dataset: alignment at t_k, not before t_{k+1}', DS, [("when = tip_ns[1:] if align == 'before_next' else tip_ns[:-1]", 'when = tip_ns[:-1]')], [DS_T]),
    # -- models and training ---------------------------------------------------------------------
    Mutant('rbf: the ridge does not grow on a retry', 'src/dkmpc_model/dkmpc_model/rbf.py', [('ridge = max(ridge * 10.0, 1e-9)', 'ridge = max(ridge * 1.0, 1e-9)')], ['src/dkmpc_model/test/test_model_rbf.py']),
    Mutant('rbf: stability test inverted', 'src/dkmpc_model/dkmpc_model/rbf.py', [('if radius <= cfg.max_radius or attempt', 'if radius > cfg.max_radius or attempt')], ['src/dkmpc_model/test/test_model_rbf.py']),
    Mutant('train: learning rate not halved', 'src/dkmpc_model/dkmpc_model/train_deep.py', [("g['lr'] *= 0.5", "g['lr'] *= 1.0")], ['src/dkmpc_model/test/test_model_training.py', '-k', 'lr_halves']),
    Mutant('train: the last epoch returned, not the best', 'src/dkmpc_model/dkmpc_model/train_deep.py', [('    net.load_state_dict(best_state)\n', '')], ['src/dkmpc_model/test/test_model_training.py', '-k', 'lr_halves']),
    Mutant('train: unseeded', 'src/dkmpc_model/dkmpc_model/train_deep.py', [('torch.manual_seed(cfg.seed)', 'torch.seed()')], ['src/dkmpc_model/test/test_model_training.py', '-k', 'deterministic']),
    # -- the controller --------------------------------------------------------------------------
    Mutant('mpc: the clip of the QP plan removed', MPC, [("plan, status = np.clip(res.U, self.lo, self.hi), Status('solved')", "plan, status = res.U, Status('solved')")], [MPC_T]),
    Mutant('mpc: the upper bound of the condensed QP wrong', COND, [('self.ub = np.tile(p.hi, H)', 'self.ub = np.tile(p.hi, H) + 0.2')], [MPC_T]),
    Mutant('mpc: sign flip of the reference term in the condensed cost', COND, [('self.F_zr = -2.0 * GtQ', 'self.F_zr = 2.0 * GtQ')], [QP_T]),
    Mutant('mpc: sign flip of the input-rate term in the condensed cost', COND, [('self.F_up = -2.0 *', 'self.F_up = 2.0 *')], [QP_T]),
    Mutant('mpc: fallback sends zeros, not the shifted plan', MPC, [("plan, status = np.clip(warm, self.lo, self.hi), Status('fallback', res.status)", "plan, status = np.clip(0 * warm, self.lo, self.hi), Status('fallback', res.status)")], [MPC_T]),
    Mutant('mpc: time limit doubled', SOLV, [('elapsed > self.settings.time_limit_s', 'elapsed > 2 * self.settings.time_limit_s')], [MPC_T]),
    Mutant('mpc: integral winds up towards unreachable references', MPC, [('                if reach:          # anti-windup', '                if True:          # anti-windup')], [MPC_T]),
    Mutant('control loop: hold timeout doubled', 'src/dkmpc_controller/dkmpc_controller/control_loop.py', [('held > self.hold_timeout_s', 'held > 2 * self.hold_timeout_s')], ['src/dkmpc_controller/test/test_ctrl_control_loop.py']),
    Mutant('evaluate: reference taken one frame late', 'src/dkmpc_controller/dkmpc_controller/sim_closed_loop.py', [('ref = track.sample(stamps[keep])', 'ref = track.sample(stamps[keep] + dt)')], ['src/dkmpc_controller/test/test_ctrl_evaluate.py']),
    Mutant('evaluate: the plant changes run on the base plant', 'src/dkmpc_controller/dkmpc_controller/plant_changes.py', [('run_plan(plan, plant, ctx', 'run_plan(plan, base, ctx')], ['src/dkmpc_controller/test/test_ctrl_evaluate.py']),
    # -- ROS glue --------------------------------------------------------------------------------
    Mutant('qos: stream writers best effort', 'src/dkmpc_ros/dkmpc_ros/qos.py', [('STREAM_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE', 'STREAM_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.BEST_EFFORT')], ['src/dkmpc_controller/test/test_ctrl_nodes_graph.py', '-k', 'time_limit']),
    Mutant('qos: latched topics volatile', 'src/dkmpc_ros/dkmpc_ros/qos.py', [('                     durability=DurabilityPolicy.TRANSIENT_LOCAL)', '                     durability=DurabilityPolicy.VOLATILE)')], ['src/dkmpc_controller/test/test_ctrl_nodes_graph.py', '-k', 'time_limit']),
    Mutant('record: latched when any publisher is', 'src/dkmpc_model/dkmpc_model/record_cli.py', [('latched = bool(endpoints) and all(', 'latched = bool(endpoints) and any(')], ['src/dkmpc_model/test/test_data_record_graph.py', '-k', 'subscription_qos']),
    Mutant('encoder: max_batch off by one', 'src/dkmpc_model/dkmpc_model/encoder_node.py', [('if n > limit:', 'if n > limit + 1:')], ['src/dkmpc_model/test/test_model_encoder_graph.py', '-k', 'round_trip']),
    Mutant('tracker: never stale', 'src/chordata_driver/chordata_driver/tracker_core.py', [('return self.last_arrival is None or now - self.last_arrival > self.stale_after_s', 'return self.last_arrival is None')], ['src/chordata_driver/test/test_driver_tracker.py', '-k', 'frame_rate']),
    # -- the valve driver and its serial protocol ------------------------------------------------
    Mutant('valves: watchdog comparison inverted', 'src/chordata_driver/chordata_driver/valve_core.py', [('if age > self.limits.watchdog_timeout_s:', 'if age < self.limits.watchdog_timeout_s:')], [VALVE_T]),
    Mutant('valves: rate limit doubled', 'src/chordata_driver/chordata_driver/valve_core.py', [('max_delta = self.limits.max_rate_kpa_s * dt', 'max_delta = 2 * self.limits.max_rate_kpa_s * dt')], [VALVE_T]),
    Mutant('valves: no upper clamp', 'src/chordata_driver/chordata_driver/valve_core.py', [('clipped = np.clip(p, self.limits.lo_kpa, self.limits.hi_kpa)', 'clipped = np.maximum(p, self.limits.lo_kpa)')], [VALVE_T]),
    Mutant('serial: CRC byte order of the encoder', SERIAL, [("struct.pack('>H', crc16_ccitt(body))", "struct.pack('<H', crc16_ccitt(body))")], [VALVE_T]),
    Mutant('serial: CRC coverage of the encoder (without LEN)', SERIAL, [("struct.pack('>H', crc16_ccitt(body))", "struct.pack('>H', crc16_ccitt(body[1:]))")], [VALVE_T]),
    Mutant('serial: CRC byte order, encoder and decoder alike', SERIAL,
           [("struct.pack('>H', crc16_ccitt(body))", "struct.pack('<H', crc16_ccitt(body))"),
            ("crc = struct.unpack('>H', self._buf[2 + length:total])[0]", "crc = struct.unpack('<H', self._buf[2 + length:total])[0]")],
           [GOLDEN_T]),
    Mutant('serial: CRC coverage without LEN, encoder and decoder alike', SERIAL,
           [("struct.pack('>H', crc16_ccitt(body))", "struct.pack('>H', crc16_ccitt(body[1:]))"),
            ('if crc16_ccitt(body) != crc:', 'if crc16_ccitt(body[1:]) != crc:')],
           [GOLDEN_T]),
    Mutant('serial: CRC init 0x0000 (CRC-16/XMODEM)', SERIAL, [('def crc16_ccitt(data: bytes, crc: int = 0xFFFF)', 'def crc16_ccitt(data: bytes, crc: int = 0x0000)')], [VALVE_T]),
]


def package_dir(rel):
    """src/PKG/PKG/mod.py -> (ROOT/src/PKG/PKG, 'PKG', 'mod.py' relative to it)."""
    parts = Path(rel).parts
    return ROOT.joinpath(*parts[:3]), parts[2], Path(*parts[3:])


def apply(m: Mutant, tmp: Path):
    pkg_src, pkg, inner = package_dir(m.path)
    dst = tmp / pkg
    shutil.copytree(pkg_src, dst, ignore=shutil.ignore_patterns('__pycache__'))
    f = dst / inner
    text = f.read_text()
    for old, new in m.edits:
        n = text.count(old)
        if n != 1:
            raise SystemExit(f'mutant {m.name!r}: {old!r} occurs {n} times in {m.path} (must be once)')
        text = text.replace(old, new)
    f.write_text(text)
    return pkg, inner


def env_with(tmp):
    env = os.environ.copy()
    env['PYTHONPATH'] = f'{tmp}:{env.get("PYTHONPATH", "")}'
    env['PYTHONDONTWRITEBYTECODE'] = '1'
    return env


def run_tests(args, env, timeout):
    cmd = [sys.executable, '-m', 'pytest', '-x', '-q', '-p', 'no:warnings', *args]
    try:
        r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, 'timeout'
    failed = [line.split(' ')[1] for line in r.stdout.splitlines() if line.startswith(('FAILED ', 'ERROR '))]
    last = r.stdout.strip().splitlines()[-1:] or ['']
    return r.returncode, failed[0] if failed else last[0]


def run_mutant(m: Mutant, timeout):
    with tempfile.TemporaryDirectory(prefix='dkmpc-mutant-') as tmp:
        pkg, inner = apply(m, Path(tmp))
        env = env_with(tmp)
        mod = '.'.join((pkg, *inner.with_suffix('').parts))
        where = subprocess.run([sys.executable, '-c', f'import {mod} as m; print(m.__file__)'], env=env,
                               capture_output=True, text=True, cwd='/')
        if not where.stdout.strip().startswith(tmp):
            raise SystemExit(f'mutant {m.name!r}: {mod} was not imported from the copy: {where.stdout}{where.stderr}')
        rc, what = run_tests(m.tests, env, timeout)
    return rc, what


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('names', nargs='*', help='run only mutants whose name contains one of these')
    ap.add_argument('--list', action='store_true', help='list the mutants and their tests')
    ap.add_argument('--timeout', type=float, default=300.0, help='seconds per mutant (default 300)')
    ap.add_argument('--no-baseline', action='store_true', help='skip running the tests on the unmutated tree')
    args = ap.parse_args()
    chosen = [m for m in MUTANTS if not args.names or any(n in m.name for n in args.names)]
    if args.list:
        for m in chosen:
            print(f'{m.name:62s} {" ".join(m.tests)}{"  (pending: " + m.pending + ")" if m.pending else ""}')
        return 0
    if not args.no_baseline:          # the tests must pass on the real tree, or a kill means nothing
        selections = list(dict.fromkeys(tuple(m.tests) for m in chosen))
        for sel in selections:
            rc, what = run_tests(sel, os.environ.copy(), args.timeout)
            if rc != 0:
                print(f'baseline: {" ".join(sel)} fails on the unmutated tree ({what}); fix that first')
                return 2
        print(f'baseline: the {len(selections)} test selections pass on the unmutated tree', flush=True)
    survived, pending = [], []
    t0 = time.monotonic()
    for m in chosen:
        t = time.monotonic()
        rc, what = run_mutant(m, args.timeout)
        if rc == 0:
            verdict = 'pending' if m.pending else 'SURVIVED'
            (pending if m.pending else survived).append(m)
        elif rc is None:
            verdict, what = 'killed', 'timeout'
        else:
            verdict = 'killed'
        extra = f'  [{m.pending}]' if m.pending and rc == 0 else ''
        print(f'{verdict:8s} {m.name:62s} {time.monotonic() - t:5.1f} s  {what}{extra}', flush=True)
    n = len(chosen)
    print(f'\n{n - len(survived) - len(pending)} of {n} mutants killed, {len(survived)} survived, '
          f'{len(pending)} pending ({time.monotonic() - t0:.0f} s)')
    for m in survived:
        print(f'  SURVIVED: {m.name} ({m.path}; tests: {" ".join(m.tests)})')
    for m in pending:
        print(f'  pending: {m.name}: {m.pending}')
    return 1 if survived else 0


if __name__ == '__main__':
    sys.exit(main())
