#!/usr/bin/env python3
"""Mutation check: a curated list of mutations of the cores, each must make its tests fail.

Each mutant is a textual replacement in one source file (every `old` must occur exactly once), and
optionally in more files with it (`also`).  A change to a Python module is applied to a copy of its
package in a temporary folder, which goes first on PYTHONPATH (the in-process tests and the
executables the graph tests start both import it from there); a change to a config file
(src/PKG/config/FILE.yaml) is applied to a copy of the package's installed share folder in an
overlay prefix that goes first on AMENT_PREFIX_PATH, so `install/PKG/share/PKG/config/FILE.yaml` as
the tests and nodes find it (get_package_share_directory) is the mutated one.  The checkout is never
modified; only the tests that cover the mutant run (pytest -x).
The `default ...` mutants change a documented safety, convention or timing default (README "Safety",
the defaults table) in the dataclass and the shipped yaml together; the fast-lane tests must notice.
A mutant is killed when they fail; one that survives is printed as SURVIVED (exit status 1),
unless it is marked pending (killed by work on another branch; listed, not counted).

    ./dkmpc bench mutants             # all (about 5 minutes on 2 cores)
    ./dkmpc bench mutants --list      # names and tests only
    ./dkmpc bench mutants NAME ...    # some of them (names containing NAME: `default` for the defaults)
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

import yaml as yaml_lib

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Mutant:
    name: str
    path: str                     # the source file, relative to ROOT
    edits: list                   # [(old, new)]: each old occurs exactly once
    tests: list                   # pytest arguments (files, ::names, -k ...)
    pending: str = ''             # why it may survive here (killed by work elsewhere)
    also: list = field(default_factory=list)   # [(path, [(old, new)])]: files changed with it (code or yaml)
    killed_by: str = field(default='', repr=False)

    def changes(self):
        return [(self.path, self.edits), *self.also]


SIM, PHYS = 'src/chordata_sim/chordata_sim/', 'src/chordata_sim/test/test_sim_physics.py'
AL = 'src/dkmpc_model/dkmpc_model/data/alignment.py'
DS_T = 'src/dkmpc_model/test/test_data_dataset.py'
AL_T = 'src/dkmpc_model/test/test_model_alignment.py'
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
    Mutant('sim: /clock at the present, off the tracker grid', SIM + 'sim_node.py', [('                self.pub_clock.publish(cv.clock(self.epoch_ns + clock_ns))', '                self.pub_clock.publish(cv.clock(now))')], ['src/chordata_sim/test/test_sim_node_graph.py', '-k', 'faster']),
    Mutant('sim: a late tick jumps /clock over the periods it missed', SIM + 'sim_node.py', [('    first = max(clock_ns + period_ns, period_start - (CLOCK_BURST - 1) * period_ns)', '    first = period_start')], ['src/chordata_sim/test/test_sim_node_ticks.py']),
    # -- the alignment rule (dataset, collect_sim, the control loop) -----------------------------
    Mutant('alignment: gap boundary exclusive (1.5x is a dropout)', AL, [('return np.asarray(gap_ns) <= limit_ns', 'return np.asarray(gap_ns) < limit_ns')], [DS_T, AL_T]),
    Mutant('alignment: off by one (command <= t_{k+1})', AL, [("= 'left' if align == 'before_next' else 'right'", "= 'right'")], [DS_T, AL_T]),
    Mutant('alignment: at t_k, not before t_{k+1}', AL, [("when = t_next if align == 'before_next' else t_k", 'when = t_k')], [DS_T, AL_T]),
    Mutant('alignment: online latency counts only the commands after the stamp', AL, [('if t >= stamp_s - STAMP_TOLERANCE_S)', 'if t > stamp_s + STAMP_TOLERANCE_S)')], [AL_T]),
    # -- models and training ---------------------------------------------------------------------
    Mutant('rbf: the ridge does not grow on a retry', 'src/dkmpc_model/dkmpc_model/training/rbf.py', [('ridge = max(ridge * 10.0, 1e-9)', 'ridge = max(ridge * 1.0, 1e-9)')], ['src/dkmpc_model/test/test_model_rbf.py']),
    Mutant('rbf: stability test inverted', 'src/dkmpc_model/dkmpc_model/training/rbf.py', [('if radius <= cfg.max_radius or attempt', 'if radius > cfg.max_radius or attempt')], ['src/dkmpc_model/test/test_model_rbf.py']),
    Mutant('train: learning rate not halved', 'src/dkmpc_model/dkmpc_model/training/deep.py', [("g['lr'] *= 0.5", "g['lr'] *= 1.0")], ['src/dkmpc_model/test/test_model_training.py', '-k', 'lr_halves']),
    Mutant('train: the last epoch returned, not the best', 'src/dkmpc_model/dkmpc_model/training/deep.py', [('    net.load_state_dict(best_state)\n', '')], ['src/dkmpc_model/test/test_model_training.py', '-k', 'lr_halves']),
    Mutant('train: unseeded', 'src/dkmpc_model/dkmpc_model/training/deep.py', [('torch.manual_seed(cfg.seed)', 'torch.seed()')], ['src/dkmpc_model/test/test_model_training.py', '-k', 'deterministic']),
    # -- the controller --------------------------------------------------------------------------
    Mutant('mpc: the clip of the QP plan removed', MPC, [("plan, status = clip(res.U, self.lo, self.hi), Status('solved')", "plan, status = res.U, Status('solved')")], [MPC_T]),
    Mutant('mpc: the upper bound of the condensed QP wrong', COND, [('self.ub = np.tile(p.hi, H)', 'self.ub = np.tile(p.hi, H) + 0.2')], [MPC_T]),
    Mutant('mpc: sign flip of the reference term in the condensed cost', COND, [('self.F_zr = -2.0 * GtQ', 'self.F_zr = 2.0 * GtQ')], [QP_T]),
    Mutant('mpc: sign flip of the input-rate term in the condensed cost', COND, [('self.F_up = -2.0 *', 'self.F_up = 2.0 *')], [QP_T]),
    Mutant('mpc: fallback sends zeros, not the shifted plan', MPC, [("plan, status = clip(warm, self.lo, self.hi), Status('fallback', res.status)", "plan, status = clip(0 * warm, self.lo, self.hi), Status('fallback', res.status)")], [MPC_T]),
    Mutant('mpc: time limit doubled', SOLV, [('elapsed > self.settings.time_limit_s', 'elapsed > 2 * self.settings.time_limit_s')], [MPC_T]),
    Mutant('mpc: integral winds up towards unreachable references', 'src/dkmpc_controller/dkmpc_controller/estimator.py', [('        if reach:                        # anti-windup', '        if True:                        # anti-windup')], [MPC_T]),
    Mutant('control loop: hold timeout doubled', 'src/dkmpc_controller/dkmpc_controller/control_loop.py', [('held > self.hold_timeout_s', 'held > 2 * self.hold_timeout_s')], ['src/dkmpc_controller/test/test_ctrl_control_loop.py']),
    Mutant('evaluate: reference taken one frame late', 'src/dkmpc_controller/dkmpc_controller/closed_loop_in_process.py', [('ref = track.sample(t_s[keep])', 'ref = track.sample(t_s[keep] + dt)')], ['src/dkmpc_controller/test/test_ctrl_evaluate.py']),
    Mutant('evaluate: the plant changes run on the base plant', 'src/dkmpc_controller/dkmpc_controller/plant_changes.py', [('run_plan(plan, plant, ctx', 'run_plan(plan, base, ctx')], ['src/dkmpc_controller/test/test_ctrl_evaluate.py']),
    # -- ROS glue --------------------------------------------------------------------------------
    Mutant('mpc node: on sim time a step over several periods ticks each', 'src/dkmpc_controller/dkmpc_controller/mpc_node.py', [('    return True, next_ns + period_ns * ((t_ns - next_ns) // period_ns + 1)', '    return True, next_ns + period_ns')], ['src/dkmpc_controller/test/test_ctrl_sim_time_ticks.py']),
    Mutant('conversions: a path read in place aligns from the buffer, not the payload', 'src/dkmpc_common/dkmpc_common/conversions.py', [('        return offset + (4 - offset) % size', '        return offset + (-offset) % size')], ['src/dkmpc_common/test/test_conversions.py']),
    Mutant('processes: children inherit an ignored SIGINT', 'src/dkmpc_ros/dkmpc_ros/processes.py', [('        sigint_as_ctrl_c()\n        self.cmd', '        self.cmd')], ['src/dkmpc_ros/test/test_processes_sigint.py']),
    Mutant('cpu kernels: numpy and torch on the CPU\'s own kernel path', 'src/dkmpc_common/dkmpc_common/__init__.py', [('\ncpu_kernels.pin()\n', '\n')], ['src/dkmpc_common/test/test_cpu_kernels.py']),
    Mutant('cpu kernels: the simulator loads numpy before the pin', 'src/chordata_sim/chordata_sim/__init__.py', [('\nimport dkmpc_common  #', '\n#')], ['src/dkmpc_common/test/test_cpu_kernels.py']),
    Mutant('train: denormal flushing left set after training', 'src/dkmpc_model/dkmpc_model/training/deep.py', [('        torch.set_flush_denormal(was)\n', '        pass\n')], ['src/dkmpc_model/test/test_model_training.py', '-k', 'flushes_denormals']),
    Mutant('train: --reconstruct tips decodes the whole state', 'src/dkmpc_model/dkmpc_model/models/losses.py', [('(Xw[:, 1:, :k] - net.decode(Z_hat)[..., :k])', '(Xw[:, 1:] - net.decode(Z_hat))')], ['src/dkmpc_model/test/test_model_net.py', '-k', 'reconstruct']),
    Mutant('train: fit does not tell training the tips\' width', 'src/dkmpc_model/dkmpc_model/training/pipeline.py', [("tip_width=(D + 1) * meta['n_tip'])", 'tip_width=None)')], ['src/dkmpc_model/test/test_model_training.py', '-k', 'reconstruct']),
    Mutant('sim: the tip and state writers keep 20 samples at any real-time factor', 'src/chordata_sim/chordata_sim/sim_node.py', [('stream = stream_qos(self.cfg.tracker.rate_hz, self.rtf)', 'stream = qos.STREAM_OUT')], ['src/chordata_sim/test/test_sim_node_ticks.py', '-k', 'history']),
    Mutant('observer: the steady-state gain after every gap', 'src/dkmpc_controller/dkmpc_controller/estimator.py', [('            self.x = x + self.gain(len(before)) @ innov', '            self.x = x + self.L @ innov'), ('        n = max(int(n), 1)\n        L = self._gains.get(n)', '        n = 1\n        L = self._gains.get(n)')], ['src/dkmpc_controller/test/test_ctrl_estimator.py', '-k', 'gap']),
    Mutant('lean: the fold corrects with the steady-state gain after every gap', 'src/dkmpc_controller/dkmpc_controller/lean.py', [('            return xa + est.gain(len(before)) @ (np.vstack', '            return xa + est.L @ (np.vstack')], ['src/dkmpc_controller/test/test_ctrl_lean.py', '-k', 'recorded_closed_loop']),
    Mutant('control loop: a late pose predicted over the ticks, not the periods between the stamps', 'src/dkmpc_controller/dkmpc_controller/control_loop.py', [('                since = alignment.periods_between(previous, stamp, self.dt)', '                since = None')], ['src/dkmpc_controller/test/test_ctrl_control_loop.py', '-k', 'late']),
    Mutant('qos: stream writers best effort', 'src/dkmpc_ros/dkmpc_ros/qos.py', [('STREAM_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE', 'STREAM_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.BEST_EFFORT')], ['src/dkmpc_controller/test/test_ctrl_nodes_graph.py', '-k', 'time_limit']),
    Mutant('qos: latched topics volatile', 'src/dkmpc_ros/dkmpc_ros/qos.py', [('                     durability=DurabilityPolicy.TRANSIENT_LOCAL)', '                     durability=DurabilityPolicy.VOLATILE)')], ['src/dkmpc_controller/test/test_ctrl_nodes_graph.py', '-k', 'time_limit']),
    Mutant('play: 10 % ahead of the recorded timing', 'src/dkmpc_model/dkmpc_model/play_cli.py', [('            if now >= offset:\n', '            if now >= offset * 0.9:\n')], ['src/dkmpc_model/test/test_play_graph.py', '-k', 'message_for_message']),
    Mutant('record: latched when any publisher is', 'src/dkmpc_model/dkmpc_model/record_cli.py', [('latched = bool(endpoints) and all(', 'latched = bool(endpoints) and any(')], ['src/dkmpc_model/test/test_data_record_graph.py', '-k', 'subscription_qos']),
    Mutant('encoder: max_batch off by one', 'src/dkmpc_model/dkmpc_model/encoder_node.py', [('if n > limit:', 'if n > limit + 1:')], ['src/dkmpc_model/test/test_model_encoder_graph.py', '-k', 'round_trip']),
    Mutant('arm geometry: the bowl flatter', 'src/dkmpc_common/dkmpc_common/arm_geometry.py', [('BOWL_CURVATURE_M = 0.6 ', 'BOWL_CURVATURE_M = 0.7 ')], ['src/dkmpc_common/test/test_arm_geometry.py']),
    Mutant('arm geometry: the millimetre rule without the distance', 'src/dkmpc_common/dkmpc_common/arm_geometry.py', [('if not float(np.linalg.norm(p)) > MM_AS_M_MIN_M:', 'if False:')], ['src/dkmpc_common/test/test_arm_geometry.py']),
    Mutant('tracker: never stale', 'src/chordata_driver/chordata_driver/tracker_core.py', [('return self.last_arrival is None or now - self.last_arrival > self.stale_after_s', 'return self.last_arrival is None')], ['src/chordata_driver/test/test_driver_tracker.py', '-k', 'frame_rate']),
    # -- the valve driver and its serial protocol ------------------------------------------------
    Mutant('valves: watchdog comparison inverted', 'src/chordata_driver/chordata_driver/valve_core.py', [('if age > self.limits.watchdog_timeout_s:', 'if age < self.limits.watchdog_timeout_s:')], [VALVE_T]),
    Mutant('valves: the tick judges the watchdog before taking waiting commands', 'src/chordata_driver/chordata_driver/valves_node.py', [('        self._take_waiting_commands()\n        trips', '        trips')], ['src/chordata_driver/test/test_driver_nodes.py', '-k', 'stalled']),
    Mutant('valves: the state writer keeps 20 samples (0.29 s at 50 Hz and a write per command)', 'src/chordata_driver/chordata_driver/valves_node.py', [('qos.stream_out(s.rate_hz * (2 if s.write_on_command else 1))', 'qos.STREAM_OUT')], ['src/chordata_driver/test/test_driver_nodes.py', '-k', 'second_of_states']),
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


# -- documented defaults, changed in the dataclass and the shipped yaml together (README "Safety") --
DRV_SET, DRV_CFG = 'src/chordata_driver/chordata_driver/settings.py', 'src/chordata_driver/config/'
CTL_SET, CTL_CFG = 'src/dkmpc_controller/dkmpc_controller/settings.py', 'src/dkmpc_controller/config/'
DRV_D = 'src/chordata_driver/test/test_driver_defaults.py::'
CTL_D = 'src/dkmpc_controller/test/test_ctrl_defaults.py::'
SIM_TIME = CTL_D + 'TestTheNodeOnSimTime::'
QOS = 'src/dkmpc_ros/dkmpc_ros/qos.py'


def default(name, code, edit, yaml=None, yaml_edit=None, tests=()):
    """A default mutant: `edit` in the code, `yaml_edit` in the shipped yaml (where the yaml has it)."""
    return Mutant('default ' + name, code, [edit], list(tests),
                  also=[(yaml, [yaml_edit])] if yaml else [])


def field_default(name, code, fld, old, new, yaml=None, tests=(), after=''):
    """A default mutant of one settings field, OLD -> NEW in the dataclass (`fld: TYPE = param(OLD,` then
    `after`, which makes a field name that occurs twice in the file unique) and in the shipped yaml
    (`fld: OLD`): each value written once here, as each file writes it (repr; the yaml of ./dkmpc config)."""
    def code_text(v):
        return f'{fld}: {type(v).__name__} = param({v!r},{after}'

    def yaml_text(v):
        return f'{fld}: ' + yaml_lib.safe_dump([v], default_flow_style=True, width=1000).strip()[1:-1]
    return default(name, code, (code_text(old), code_text(new)), yaml,
                   (yaml_text(old), yaml_text(new)) if yaml else None, tests)


VALVES_Y, TRACKER_Y, MPC_Y = DRV_CFG + 'valves.yaml', DRV_CFG + 'tracker.yaml', CTL_CFG + 'mpc.yaml'
ARM_GEO = 'src/dkmpc_common/dkmpc_common/arm_geometry.py'
BOX_TESTS = [DRV_D + 'test_tips_outside_the_plausible_box_are_not_published',
             CTL_D + 'test_the_reference_node_refuses_a_path_outside_the_documented_box']


def box_default(name, edit, yaml_edit, tests=BOX_TESTS):
    """A mutant of the one plausibility box, with the tracker's and the reference's yaml: a default of both
    rows of the defaults table (test_defaults_table), so named after both."""
    return Mutant(f'default tracker: {name} = default reference: {name} (one box)', ARM_GEO, [edit], list(tests),
                  also=[(DRV_CFG + 'tracker.yaml', [yaml_edit]), (CTL_CFG + 'reference.yaml', [yaml_edit])])


DEFAULT_MUTANTS = [
    # -- the valve driver (valves.yaml) ---------------------------------------------------------------
    field_default('valves: watchdog_timeout_s 0.25 -> 0.5 s', DRV_SET, 'watchdog_timeout_s', 0.25, 0.5, VALVES_Y,
                  [DRV_D + 'test_valves_vent_after_the_documented_silence_and_not_before']),
    field_default('valves: watchdog_timeout_s 0.25 -> 0.1 s', DRV_SET, 'watchdog_timeout_s', 0.25, 0.1, VALVES_Y,
                  [DRV_D + 'test_valves_vent_after_the_documented_silence_and_not_before']),
    field_default('valves: limits.max_kpa 40 -> 35 kPa', DRV_SET, 'max_kpa', [40.0], [35.0], VALVES_Y,
                  [DRV_D + 'test_valves_clamp_to_the_documented_range']),
    field_default('valves: limits.min_kpa 0 -> 2 kPa', DRV_SET, 'min_kpa', [0.0], [2.0], VALVES_Y,
                  [DRV_D + 'test_valves_clamp_to_the_documented_range']),
    field_default('valves: rated_max_kpa 40 -> 50 kPa', DRV_SET, 'rated_max_kpa', 40.0, 50.0, VALVES_Y,
                  [DRV_D + 'test_valves_refuse_limits_above_the_rated_pressure']),
    field_default('valves: max_rate_kpa_s 200 -> 400 kPa/s', DRV_SET, 'max_rate_kpa_s', 200.0, 400.0, VALVES_Y,
                  [DRV_D + 'test_valves_ramp_at_the_documented_rate_and_a_stall_does_not_jump']),
    field_default('valves: max_step_dt_s 0.1 -> 0.5 s', DRV_SET, 'max_step_dt_s', 0.1, 0.5, VALVES_Y,
                  [DRV_D + 'test_valves_ramp_at_the_documented_rate_and_a_stall_does_not_jump']),
    field_default('valves: n_channels 9 -> 8', DRV_SET, 'n_channels', 9, 8, VALVES_Y,
                  [DRV_D + 'test_valves_take_nine_channels'], after=" 'number of pressure channels'"),
    field_default('valves: autostart false -> true', DRV_SET, 'autostart', False, True, VALVES_Y,
                  [DRV_D + 'test_valves_wait_unconfigured_without_autostart']),
    # -- QoS of the streams (dkmpc_ros/qos.py; no yaml) ---------------------------------------------------
    default('qos: stream readers (STREAM_IN) reliable', QOS,
            ('STREAM_IN = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.BEST_EFFORT', 'STREAM_IN = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.RELIABLE'),
            tests=[DRV_D + 'test_the_valves_read_commands_best_effort_and_write_their_state_reliable', SIM_TIME + 'test_the_command_stream_qos']),
    default('qos: stream writers (STREAM_OUT) best effort', QOS,
            ('STREAM_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.RELIABLE', 'STREAM_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20, reliability=ReliabilityPolicy.BEST_EFFORT'),
            tests=[DRV_D + 'test_the_valves_read_commands_best_effort_and_write_their_state_reliable', SIM_TIME + 'test_the_command_stream_qos']),
    default('qos: stream writers (STREAM_OUT) keep the last 5, not 20', QOS,
            ('STREAM_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,', 'STREAM_OUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,'),
            tests=[SIM_TIME + 'test_the_command_stream_qos']),
    # -- the tracker (tracker.yaml) ---------------------------------------------------------------------
    # the plausibility box has one home (dkmpc_common/arm_geometry.py): the tracker and the reference node change together
    box_default('plausible.max_m z 0.8 -> 1.0 m', ('PLAUSIBLE_MAX_M = (0.6, 0.6, 0.8)', 'PLAUSIBLE_MAX_M = (0.6, 0.6, 1.0)'),
                ('max_m: [0.6, 0.6, 0.8]', 'max_m: [0.6, 0.6, 1.0]')),
    box_default('plausible.min_m x, y -0.6 -> -0.7 m', ('PLAUSIBLE_MIN_M = (-0.6, -0.6, -0.3)', 'PLAUSIBLE_MIN_M = (-0.7, -0.7, -0.3)'),
                ('min_m: [-0.6, -0.6, -0.3]', 'min_m: [-0.7, -0.7, -0.3]'), tests=[DRV_D + 'test_tips_outside_the_plausible_box_are_not_published']),
    box_default('plausible.min_m z -0.3 -> -0.5 m', ('PLAUSIBLE_MIN_M = (-0.6, -0.6, -0.3)', 'PLAUSIBLE_MIN_M = (-0.6, -0.6, -0.5)'),
                ('min_m: [-0.6, -0.6, -0.3]', 'min_m: [-0.6, -0.6, -0.5]')),
    field_default('tracker: stale_after_s 1 -> 5 s', DRV_SET, 'stale_after_s', 1.0, 5.0, TRACKER_Y,
                  [DRV_D + 'test_diagnostics_say_no_frames_after_the_documented_silence']),
    field_default('tracker: mtc.rotation conjugate -> as_read', DRV_SET, 'rotation', 'conjugate', 'as_read', TRACKER_Y,
                  [DRV_D + 'test_a_marker_turning_about_the_tip_gives_the_true_tip']),
    field_default('tracker: mtc.template_index_base auto -> 1', DRV_SET, 'template_index_base', 'auto', '1', TRACKER_Y,
                  [DRV_D + 'test_the_tip_marker_is_found_whichever_base_the_sdk_counts_templates_from']),
    field_default('tracker: mtc.template_index_base auto -> 0', DRV_SET, 'template_index_base', 'auto', '0', TRACKER_Y,
                  [DRV_D + 'test_the_tip_marker_is_found_whichever_base_the_sdk_counts_templates_from']),
    field_default('tracker: clock.mode auto -> arrival', DRV_SET, 'mode', 'auto', 'arrival', TRACKER_Y,
                  [DRV_D + 'test_frames_are_stamped_by_the_documented_clock']),
    field_default('tracker: clock.mode auto -> device', DRV_SET, 'mode', 'auto', 'device', TRACKER_Y,
                  [DRV_D + 'test_frames_are_stamped_by_the_documented_clock']),
    field_default('tracker: udp.allowed_sources loopback -> any', DRV_SET, 'allowed_sources', ['127.0.0.1'], ['0.0.0.0/0'], TRACKER_Y,
                  [DRV_D + 'test_only_loopback_senders_are_heard']),
    default('tracker: units, UDP frames read as millimetres', 'src/chordata_driver/chordata_driver/udp_backend.py',
            ('return Frame(v[0], True, np.array(v[1:4]) * 1000.0, q)', 'return Frame(v[0], True, np.array(v[1:4]), q)'),
            tests=[DRV_D + 'test_tips_outside_the_plausible_box_are_not_published']),
    default('tracker: units, the MTC shift read as metres', 'src/chordata_driver/chordata_driver/mtc_backend.py',
            ('return Frame(t.value, True, np.array(shift[:]), q)', 'return Frame(t.value, True, np.array(shift[:]) * 1000.0, q)'),
            tests=[DRV_D + 'test_a_marker_turning_about_the_tip_gives_the_true_tip']),
    # -- the controller (mpc.yaml, reference.yaml) -------------------------------------------------------
    field_default('mpc: control_rate_hz 20 -> 10 Hz', CTL_SET, 'control_rate_hz', 20.0, 10.0, MPC_Y,
                  [SIM_TIME + 'test_the_mpc_commands_at_the_documented_control_rate']),
    field_default('mpc: pose_timeout_s 0.5 -> 1.0 s', CTL_SET, 'pose_timeout_s', 0.5, 1.0, MPC_Y,
                  [SIM_TIME + 'test_the_mpc_stops_planning_after_the_documented_pose_timeout']),
    field_default('mpc: on_pose_timeout hold -> vent', CTL_SET, 'on_pose_timeout', 'hold', 'vent', MPC_Y,
                  [SIM_TIME + 'test_the_mpc_holds_the_last_command_then_vents_after_the_documented_hold_timeout']),
    field_default('mpc: hold_timeout_s 2 -> 5 s', CTL_SET, 'hold_timeout_s', 2.0, 5.0, MPC_Y,
                  [SIM_TIME + 'test_the_mpc_holds_the_last_command_then_vents_after_the_documented_hold_timeout']),
    field_default('mpc: time_limit_s 20 -> 40 ms', CTL_SET, 'time_limit_s', 0.02, 0.04, MPC_Y,
                  [MPC_T + '::test_the_nodes_default_20_ms_limit_turns_a_late_solve_into_a_fallback']),
    field_default('mpc: pose_margin_m 0.1 -> 0.2 m', MPC, 'pose_margin_m', 0.1, 0.2, MPC_Y,
                  [CTL_D + 'test_poses_further_than_the_documented_margin_outside_the_training_range_are_no_pose']),
    field_default('mpc: pose_limit_m 2 -> 5 m', MPC, 'pose_limit_m', 2.0, 5.0, MPC_Y,
                  [CTL_D + 'test_poses_further_than_the_documented_distance_from_the_base_are_no_pose']),
    field_default('mpc: u_max_kpa 40 -> 30 kPa', MPC, 'u_max_kpa', 40.0, 30.0, MPC_Y,
                  [CTL_D + 'test_commands_stay_within_the_documented_pressure_bounds']),
    field_default('mpc: u_min_kpa 0 -> 5 kPa', MPC, 'u_min_kpa', 0.0, 5.0, MPC_Y,
                  [CTL_D + 'test_commands_stay_within_the_documented_pressure_bounds']),
]
MUTANTS += DEFAULT_MUTANTS


def package_dir(rel):
    """src/PKG/PKG/mod.py -> (ROOT/src/PKG/PKG, 'PKG', 'mod.py' relative to it)."""
    parts = Path(rel).parts
    return ROOT.joinpath(*parts[:3]), parts[2], Path(*parts[3:])


def edit(f: Path, m: Mutant, rel, edits):
    text = f.read_text()
    for old, new in edits:
        n = text.count(old)
        if n != 1:
            raise SystemExit(f'mutant {m.name!r}: {old!r} occurs {n} times in {rel} (must be once)')
        text = text.replace(old, new)
    f.write_text(text)


def overlay_share(tmp: Path, pkg):
    """tmp/prefix: an ament prefix holding a copy of PKG's installed share folder (the files, not the
    symlinks of --symlink-install) and its lib folder (a link: the executables); -> the share copy."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    prefix = tmp / 'prefix'
    share = prefix / 'share' / pkg
    if not share.exists():
        real = Path(get_package_prefix(pkg))
        shutil.copytree(get_package_share_directory(pkg), share)
        marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / pkg
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text('')
        (prefix / 'lib').mkdir(exist_ok=True)
        if (real / 'lib' / pkg).exists():
            (prefix / 'lib' / pkg).symlink_to(real / 'lib' / pkg)
    return share


def apply(m: Mutant, tmp: Path):
    """The mutant's files in tmp -> (modules that must import from tmp, packages whose share must be tmp's)."""
    modules, shares = [], []
    for rel, edits in m.changes():
        parts = Path(rel).parts
        if len(parts) > 3 and parts[0] == 'src' and parts[2] == 'config':      # src/PKG/config/FILE
            f = overlay_share(tmp, parts[1]) / Path(*parts[2:])
            shares.append(parts[1])
        else:
            pkg_src, pkg, inner = package_dir(rel)
            dst = tmp / pkg
            if not dst.exists():
                shutil.copytree(pkg_src, dst, ignore=shutil.ignore_patterns('__pycache__'))
            f = dst / inner
            modules.append('.'.join((pkg, *inner.with_suffix('').parts)))
        edit(f, m, rel, edits)
    return modules, shares


def env_with(tmp):
    env = os.environ.copy()
    env['PYTHONPATH'] = f'{tmp}:{env.get("PYTHONPATH", "")}'
    if (Path(tmp) / 'prefix').is_dir():
        env['AMENT_PREFIX_PATH'] = f'{tmp}/prefix:{env.get("AMENT_PREFIX_PATH", "")}'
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
        modules, shares = apply(m, Path(tmp))
        env = env_with(tmp)
        probe = ''.join(f'import {mod}; print({mod}.__file__)\n' for mod in modules)
        probe += ''.join(f'print(get_package_share_directory({pkg!r}))\n' for pkg in shares)
        if shares:
            probe = 'from ament_index_python.packages import get_package_share_directory\n' + probe
        where = subprocess.run([sys.executable, '-c', probe], env=env, capture_output=True, text=True, cwd='/')
        seen = where.stdout.split()
        if len(seen) != len(modules) + len(shares) or not all(p.startswith(tmp) for p in seen):
            raise SystemExit(f'mutant {m.name!r}: not all of {modules + shares} come from the copy: '
                             f'{where.stdout}{where.stderr}')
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
