"""`evaluate --graph`: one experiment through the real nodes as processes over DDS.

Starts `chordata_sim sim`, `dkmpc_controller mpc` (given the same parameter files and --set values
as the in-process run loads) and `dkmpc_controller reference`, records /chordata/tip,
/dkmpc/reference, /dkmpc/status, the commands and the mpc's step-timing diagnostics (its ticks and
missed deadlines since it started, as of its last report) in this process, and scores the run as the
in-process runner does.  Children get DDS on loopback and the caller's ROS_DOMAIN_ID (or one chosen here).
real_time_factor N > 1: the simulator publishes /clock N times faster than real time, and the mpc, the
reference and the recorder run on it (use_sim_time); the result's t_u (the commands' stamps) shows
whether the mpc kept its rate in simulated time.
"""
import os
import shutil
import tempfile
import time

import numpy as np

from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_ros import qos
from dkmpc_ros.processes import ExecutableNotFound, Process, loopback_env

from .closed_loop_result import ClosedLoopResult
from .reference_track import ReferenceTrack
from .status import Status
from .timing import STATUS_NAME

STARTUP_S = 3.0


def mpc_args(model_path, param_files, sets):
    args = ['--ros-args', '-p', f'model:={model_path}', '-p', 'encoder_check_timeout_s:=0.0']
    for f in param_files:
        args += ['--params-file', str(f)]
    for k, v in sets.items():
        args += ['-p', f'{k}:={v}']
    return args


def run_over_dds(model_path, model, traj_name, param_files, sets, seed, settle_s, log_dir=None, timeout_s=600,
                 reference_params=None, sim_params=None, real_time_factor=1.0, preview_s=0.0):
    env = loopback_env()
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=env['ROS_DOMAIN_ID'])
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Path as PathMsg
    from rclpy.parameter import Parameter

    from dkmpc_msgs.msg import ControllerStatus, PressureCommand
    own_logs = log_dir is None        # a temporary folder: kept only when the run fails (the error names it)
    log_dir = log_dir or tempfile.mkdtemp(prefix='dkmpc-eval-graph-')
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    rtf = float(real_time_factor)
    sim_time = ['-p', 'use_sim_time:=true'] if rtf > 1.0 else []
    node = rclpy.create_node('evaluate_recorder', context=ctx, parameter_overrides=[
        Parameter('use_sim_time', Parameter.Type.BOOL, rtf > 1.0)])
    tips, status, paths, cmds = [], [], [], []
    node.create_subscription(PressureCommand, topics.PRESSURE_CMD,
                             lambda m: cmds.append((cv.stamp_s(m), cv.command_to_array(m))), qos.STREAM_IN)
    node.create_subscription(PointStamped, topics.TIP,
                             lambda m: tips.append((cv.stamp_s(m), cv.point_to_array(m.point))), qos.STREAM_IN)
    node.create_subscription(ControllerStatus, topics.STATUS, status.append, qos.STATUS)
    node.create_subscription(PathMsg, topics.REFERENCE, paths.append, qos.LATCHED)
    timing = {}         # the mpc's last step-timing diagnostics: its ticks and missed deadlines so far

    def on_diagnostics(msg):
        for st in msg.status:
            if st.name.endswith(f': {STATUS_NAME}'):
                timing.update({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, qos.DIAGNOSTICS)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_until(pred, t):
        end = time.monotonic() + t
        while time.monotonic() < end and not pred():
            ex.spin_once(timeout_sec=0.02)
        return pred()

    def start(pkg, exe, *args):
        procs.append(Process.start_executable(pkg, exe, args, log_dir, env))

    procs = []
    try:
        start('chordata_sim', 'sim', '--ros-args', '-p', f'seed:={int(seed)}', '-p', f'real_time_factor:={rtf!r}',
              *[a for k, v in (sim_params or {}).items() for a in ('-p', f'{k}:={v}')])
        start('dkmpc_controller', 'mpc', *mpc_args(model_path, param_files, sets), *sim_time)
        if not spin_until(lambda: len(tips) > 5 and len(status) > 5, 60):
            raise SystemExit(f'evaluate --graph: sim or mpc did not come up (logs in {log_dir})')
        # the path starts settle_s after the mpc node has it: + STARTUP_S for the reference node's
        # start and discovery (measured: up to ~2 s on a busy 2-core host)
        start('dkmpc_controller', 'reference', '--ros-args', '-p', f'trajectory:={traj_name}', *sim_time,
              '-p', f'start_delay_s:={float(settle_s) + STARTUP_S * max(rtf, 1.0)!r}',
              *[a for k, v in (reference_params or {}).items() for a in ('-p', f'{k}:={float(v)!r}')])
        if not spin_until(lambda: paths, 60):
            raise SystemExit(f'evaluate --graph: no reference path (logs in {log_dir})')
        track = ReferenceTrack(*cv.path_to_arrays(paths[-1]))
        now = lambda: node.get_clock().now().nanoseconds * 1e-9
        spin_until(lambda: now() > track.end + 0.5, timeout_s)
    except ExecutableNotFound as e:
        raise SystemExit(f'evaluate --graph: {e}') from None
    finally:
        for p in reversed(procs):
            p.stop()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    if own_logs:
        shutil.rmtree(log_dir, ignore_errors=True)
    stamps = np.array([s for s, _ in tips])
    xyz = np.array([p for _, p in tips])
    keep = (stamps >= track.start) & (stamps <= track.end)
    in_run = [(s, Status.parse(s.qp_status)) for s in status if track.start <= cv.stamp_s(s) <= track.end]
    steps = np.array([s.step_time_s for s, st in in_run if st.planning])
    words = {}
    for _, st in in_run:
        words[st.word] = words.get(st.word, 0) + 1
    t_u = np.array([s for s, _ in cmds])
    in_cmd = (t_u >= track.start) & (t_u <= track.end)
    u = np.array([c for _, c in cmds]).reshape(-1, model.n_u)
    return ClosedLoopResult(t=stamps[keep] - track.start, tip=xyz[keep], ref=track.sample(stamps[keep]),
                            true_tip=np.full((int(keep.sum()), 3), np.nan), u=u[in_cmd],
                            t_u=t_u[in_cmd] - track.start, step_s=steps, statuses=words, preview_s=preview_s,
                            deadlines={k: int(timing[k]) for k in ('ticks', 'missed_deadlines') if k in timing})
