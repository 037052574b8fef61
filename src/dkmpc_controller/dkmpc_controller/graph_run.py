"""`evaluate --graph`: one experiment through the real nodes as processes over DDS.

Starts `chordata_sim sim`, `dkmpc_controller mpc` (with the same controller settings as the
in-process run) and `dkmpc_controller reference`, records /chordata/tip, /dkmpc/reference and
/dkmpc/status in this process, and scores the run as closed_loop does.  Children get
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID (the caller's, or one chosen here),
so no DDS traffic leaves the machine.
"""
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from .closed_loop import ClosedLoopResult

STARTUP_S = 3.0


def _exe(pkg, exe):
    from ament_index_python.packages import get_package_prefix
    path = Path(get_package_prefix(pkg)) / 'lib' / pkg / exe
    if not path.exists():
        raise SystemExit(f'evaluate --graph: {path} not found: build {pkg} (./dkmpc build)')
    return str(path)


def _ros_env():
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_LOCALHOST_ONLY', None)
    if not os.environ.get('ROS_DOMAIN_ID'):
        os.environ['ROS_DOMAIN_ID'] = str(os.getpid() % 100 + 1)
    return os.environ.copy()


def _param_args(cfg, lead):
    args = []
    for k, v in cfg.to_dict().items():
        if k in ('warm_start', 'u_init_kpa', 'reach_margin'):
            continue
        if k in ('q', 'r', 'r_rate'):
            v = list(np.atleast_1d(np.asarray(v, dtype=float)))
            v = '[' + ','.join(repr(float(x)) for x in v) + ']'
        elif isinstance(v, float):
            v = repr(v)
        args += ['-p', f'{k}:={v}']
    return args + ['-p', f'reference_lead_s:={float(lead)!r}']


class _Proc:
    def __init__(self, cmd, log_dir, env):
        self.log = open(Path(log_dir) / (Path(cmd[0]).name + '.log'), 'wb')
        self.p = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT, env=env, start_new_session=True)

    def stop(self):
        if self.p.poll() is None:
            os.kill(self.p.pid, signal.SIGINT)
            try:
                self.p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait(timeout=5)
        self.log.close()


def run_graph(model_path, model, traj_name, cfg, lead, seed, settle_s, log_dir=None, timeout_s=600):
    env = _ros_env()
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    from dkmpc_msgs.msg import ControllerStatus
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Path as PathMsg

    from .conversions import path_to_track, point_to_array, time_to_s
    log_dir = log_dir or tempfile.mkdtemp(prefix='dkmpc-eval-graph-')
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('evaluate_recorder', context=ctx)
    tips, status, paths = [], [], []
    node.create_subscription(PointStamped, '/chordata/tip',
                             lambda m: tips.append((time_to_s(m.header.stamp), point_to_array(m.point))),
                             qos_profile_sensor_data)
    node.create_subscription(ControllerStatus, '/dkmpc/status', status.append,
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(PathMsg, '/dkmpc/reference', paths.append,
                             QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_until(pred, t):
        end = time.monotonic() + t
        while time.monotonic() < end and not pred():
            ex.spin_once(timeout_sec=0.02)
        return pred()

    procs = []
    try:
        procs.append(_Proc([_exe('chordata_sim', 'sim'), '--ros-args', '-p', f'seed:={int(seed)}'], log_dir, env))
        procs.append(_Proc([_exe('dkmpc_controller', 'mpc'), '--ros-args', '-p', f'model:={model_path}',
                            '-p', 'encoder_check_timeout_s:=0.0', *_param_args(cfg, lead)], log_dir, env))
        if not spin_until(lambda: len(tips) > 5 and len(status) > 5, 60):
            raise SystemExit(f'evaluate --graph: sim or mpc did not come up (logs in {log_dir})')
        # the path starts settle_s after the mpc node has it: + STARTUP_S for the reference node's
        # start and discovery (measured: up to ~2 s on a busy 2-core host)
        procs.append(_Proc([_exe('dkmpc_controller', 'reference'), '--ros-args', '-p', f'trajectory:={traj_name}',
                            '-p', f'start_delay_s:={float(settle_s) + STARTUP_S!r}'], log_dir, env))
        if not spin_until(lambda: paths, 60):
            raise SystemExit(f'evaluate --graph: no reference path (logs in {log_dir})')
        track = path_to_track(paths[-1])
        now = lambda: node.get_clock().now().nanoseconds * 1e-9
        spin_until(lambda: now() > track.end + 0.5, timeout_s)
    finally:
        for p in reversed(procs):
            p.stop()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    stamps = np.array([s for s, _ in tips])
    xyz = np.array([p for _, p in tips])
    keep = (stamps >= track.start) & (stamps <= track.end)
    in_run = [s for s in status if track.start <= time_to_s(s.header.stamp) <= track.end]
    steps = np.array([s.step_time_s for s in in_run if not s.qp_status.startswith(('hold', 'vent'))])
    words = {}
    for s in in_run:
        w = s.qp_status.split(':')[0].split(';')[0]
        words[w] = words.get(w, 0) + 1
    return ClosedLoopResult(t=stamps[keep] - track.start, tip=xyz[keep], ref=track.sample(stamps[keep]),
                            true_tip=np.full((int(keep.sum()), 3), np.nan), u=np.zeros((0, model.n_u)),
                            t_u=np.zeros(0), step_s=steps, statuses=words)
