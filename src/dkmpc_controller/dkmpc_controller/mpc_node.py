"""ROS glue for the Koopman MPC: `ros2 run dkmpc_controller mpc --ros-args -p model:=PATH`.

Subscribes the tip (best-effort) and the reference path (transient-local), runs ControlLoop at
the control rate, publishes the pressure command (reliable) and a ControllerStatus per tick.
The model artifact is loaded locally; the encoder's latched model identity (/dkmpc/model_info),
if an encoder runs, is compared with it and a mismatch is warned about.
"""
import os

# One BLAS thread: the per-step products are small, and a multi-threaded OpenBLAS on a busy
# machine turned the H=30 step p50 from 0.7 ms into 9 ms (README, "Step time").  Set before numpy.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import json
import sys

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

from dkmpc_model.node_main import run_node
from dkmpc_msgs.msg import ControllerStatus, PressureCommand
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from std_msgs.msg import String

from . import conversions as conv
from .control_loop import ControlLoop
from .mpc import KoopmanMPC, MPCConfig

F, I = FloatingPointRange, IntegerRange
# name: (default, description, range or choices)
PARAMS = {
    'model': ('', 'path of the model artifact (.npz); required', None),
    'control_rate_hz': (20.0, 'control rate (default: the tracker rate)', F(from_value=1.0, to_value=200.0)),
    'horizon': (10, 'MPC horizon H, steps', I(from_value=1, to_value=200)),
    'q': ([1.0], 'latent weight Q: one value or n_z values', None),
    'q_scaling': ('latent', "latent: Q divided by the latent's variance over the training box | none",
                  ('latent', 'none')),
    'r': ([0.01], 'input weight R (normalised units): one value or n_u values', None),
    'r_rate': ([3.0], 'input-rate weight: one value or n_u values', None),
    'terminal_weight': (1.0, 'Q_H = terminal_weight * Q', F(from_value=0.0, to_value=1e6)),
    'solver': ('daqp', 'QP backend: daqp | osqp | osqp_condensed', ('daqp', 'osqp', 'osqp_condensed')),
    'eps_abs': (1e-4, 'OSQP absolute tolerance', F(from_value=1e-10, to_value=1.0)),
    'eps_rel': (1e-4, 'OSQP relative tolerance', F(from_value=1e-10, to_value=1.0)),
    'max_iter': (4000, 'solver iteration limit', I(from_value=1, to_value=1000000)),
    'time_limit_s': (0.02, 'a solve longer than this falls back to the shifted plan (0: none)',
                     F(from_value=0.0, to_value=10.0)),
    'u_min_kpa': (0.0, 'lower pressure bound, kPa', F(from_value=0.0, to_value=1000.0)),
    'u_max_kpa': (40.0, 'upper pressure bound, kPa', F(from_value=0.0, to_value=1000.0)),
    'delay_steps': (0, 'measurement latency predicted over, control steps', I(from_value=0, to_value=50)),
    'offset_free': ('integral', 'none | integral (reference shift) | latent (disturbance)',
                    ('none', 'integral', 'latent')),
    'integral_gain': (0.1, 'integral mode: gain per step', F(from_value=0.0, to_value=1.0)),
    'integral_limit_m': (0.02, 'integral mode: bound of the reference shift per axis, m',
                         F(from_value=0.0, to_value=1.0)),
    'integral_window_m': (0.005, 'integral mode: integrate only while the error is below this, m (0: always)',
                          F(from_value=0.0, to_value=1.0)),
    'disturbance_gain': (0.2, 'latent mode: filter gain', F(from_value=0.0, to_value=1.0)),
    'reference_lead_s': (0.0, 'references sampled this far ahead of now, s', F(from_value=-5.0, to_value=5.0)),
    'pose_timeout_s': (0.5, 'no pose for longer than this: stop planning', F(from_value=0.01, to_value=60.0)),
    'on_pose_timeout': ('hold', 'hold | vent', ('hold', 'vent')),
    'tip_topic': ('/chordata/tip', 'tip position input', None),
    'reference_topic': ('/dkmpc/reference', 'reference path input', None),
    'command_topic': ('/chordata/pressure_cmd', 'pressure command output', None),
    'status_topic': ('/dkmpc/status', 'ControllerStatus output', None),
    'model_info_topic': ('/dkmpc/model_info', "the encoder's latched model identity (std_msgs/String JSON)",
                         None),
    'encoder_check_timeout_s': (3.0, 'how long to wait for the encoder model identity at start, s',
                                F(from_value=0.0, to_value=60.0)),
}
MPC_KEYS = ('horizon', 'q', 'q_scaling', 'r', 'r_rate', 'terminal_weight', 'solver', 'eps_abs', 'eps_rel', 'max_iter',
            'time_limit_s', 'u_min_kpa', 'u_max_kpa', 'delay_steps', 'offset_free', 'integral_gain',
            'integral_limit_m', 'integral_window_m', 'disturbance_gain')


def declare(node, params):
    values = {}
    for name, (default, text, rng) in params.items():
        desc = ParameterDescriptor(description=text)
        if isinstance(rng, F):
            desc.floating_point_range = [rng]
        elif isinstance(rng, I):
            desc.integer_range = [rng]
        elif isinstance(rng, tuple):
            desc.additional_constraints = 'one of: ' + ', '.join(rng)
        values[name] = node.declare_parameter(name, default, desc).value
        if isinstance(rng, tuple) and values[name] not in rng:
            raise ValueError(f'parameter {name!r}={values[name]!r}: choose one of {", ".join(rng)}')
    return values


class MPCNode(Node):
    def __init__(self):
        super().__init__('mpc')
        p = self.p = declare(self, PARAMS)
        if not p['model']:
            raise ValueError("parameter 'model' is required: the path of a model artifact "
                             "(e.g. --ros-args -p model:=runs/dkmpc.npz)")
        from dkmpc_model.artifact import load_model
        self.model = load_model(p['model'])
        cfg = {k: p[k] for k in MPC_KEYS}
        for k in ('q', 'r', 'r_rate'):
            cfg[k] = cfg[k][0] if len(cfg[k]) == 1 else list(cfg[k])
        self.mpc = KoopmanMPC(self.model, MPCConfig.from_dict(cfg))
        dt = 1.0 / p['control_rate_hz']
        self.loop = ControlLoop(self.mpc, dt, p['pose_timeout_s'], p['on_pose_timeout'],
                                p['reference_lead_s'])
        self.name_text = f"{'dkmpc' if self.model.kind == 'deep' else 'kmpc'} {self.model.model_id}"
        reliable = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.cmd_pub = self.create_publisher(PressureCommand, p['command_topic'], reliable)
        self.status_pub = self.create_publisher(ControllerStatus, p['status_topic'], reliable)
        self.create_subscription(PointStamped, p['tip_topic'], self.on_tip, qos_profile_sensor_data)
        self.create_subscription(Path, p['reference_topic'], self.on_path, latched)
        self.timer = self.create_timer(dt, self.on_timer)
        self._encoder_seen = False
        self.create_subscription(String, p['model_info_topic'], self.on_model_info, latched)
        self._check_timer = self.create_timer(max(p['encoder_check_timeout_s'], 0.01), self.check_encoder)
        self._last_state = None
        self.get_logger().info(f'{self.name_text}: H={p["horizon"]}, solver {p["solver"]}, '
                               f'{p["control_rate_hz"]:g} Hz, offset_free={p["offset_free"]}')

    def now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def check_encoder(self):
        self._check_timer.cancel()
        if not self._encoder_seen:
            self.get_logger().info(f'no encoder model identity on {self.p["model_info_topic"]}: '
                                   'model id not cross-checked')

    def on_model_info(self, msg):
        self._encoder_seen = True
        try:
            their = json.loads(msg.data).get('model_id', '')
        except (ValueError, AttributeError):
            self.get_logger().warn(f'unreadable model info on {self.p["model_info_topic"]}: {msg.data[:80]!r}')
            return
        if their != self.model.model_id:
            self.get_logger().warn(f'the encoder serves model {their!r}, this controller uses '
                                   f'{self.model.model_id!r} ({self.p["model"]})')
        else:
            self.get_logger().info(f'the encoder serves the same model {their}')

    def on_tip(self, msg):
        ok = self.loop.on_pose(conv.time_to_s(msg.header.stamp), conv.point_to_array(msg.point), self.now())
        if not ok:
            self.get_logger().warn(f'non-finite tip pose ignored ({self.loop.nan_poses} so far)',
                                   throttle_duration_sec=2.0)

    def on_path(self, msg):
        try:
            track = conv.path_to_track(msg)
        except ValueError as e:
            self.get_logger().error(f'reference path rejected: {e}')
            return
        self.loop.on_reference(track)
        self.get_logger().info('reference cleared' if track is None else
                               f'reference: {len(msg.poses)} poses, {track.end - track.start:.1f} s')

    def on_timer(self):
        u, rep = self.loop.tick(self.now())
        stamp = self.get_clock().now().to_msg()
        self.cmd_pub.publish(conv.pressure_command(u, stamp))
        self.status_pub.publish(conv.controller_status(stamp, self.name_text, rep))
        state = rep['status'].split(':')[0].split(';')[0]
        if state != self._last_state:
            if state == 'solved':
                self.get_logger().info(f'status: {rep["status"]}')
            else:
                self.get_logger().warn(f'status: {rep["status"]}')
            self._last_state = state


def main(args=None):
    return run_node('mpc', MPCNode, args)


if __name__ == '__main__':
    sys.exit(main())
