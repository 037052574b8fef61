"""ROS glue for the Koopman MPC: `ros2 run dkmpc_controller mpc --ros-args -p model:=PATH`.

Subscribes the tip (sensor QoS), the reference path (latched) and the valves' pressure state (its
channel count is checked against the model's; for a model whose state has measured pressures they
are paired with each pose, and a missing or stale pressure state holds, then vents, as a missing
pose does), runs ControlLoop at the control rate (hold, then
vent, without a usable pose), publishes the pressure command and a ControllerStatus per tick.  Parameters:
MPCNodeSettings (settings.py; config/mpc.yaml holds the defaults); the weights, the estimator
gains and reference_lead_s may change while it runs (ros2 param set /mpc q "[300.0]"), in use
from the next tick.  The model artifact is loaded
locally; the encoder's latched model identity (/dkmpc/model_info), if an encoder runs, is compared
with it and a mismatch is warned about.
"""
import os

# One BLAS thread: the per-step products are small, and a multi-threaded OpenBLAS on a busy
# machine turned the H=30 step p50 from 0.7 ms into 9 ms (README, "Step time").  Set before numpy.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ.setdefault('OMP_NUM_THREADS', '1')

import json
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_msgs.msg import ControllerStatus, PressureCommand, PressureState
from dkmpc_ros import qos
from dkmpc_ros.node_main import run_node
from dkmpc_ros.params import declare_settings

from .control_loop import ControlLoop, pressure_max_age_for
from .mpc import KoopmanMPC
from .reference_track import ReferenceTrack
from .settings import MPCNodeSettings
from .timing import STATUS_NAME, StepTiming


def controller_status(t_ns, controller, report):
    """A ControlLoop report -> ControllerStatus (NaN where a field does not apply)."""
    return ControllerStatus(
        header=cv.header(t_ns), controller=controller,
        solve_time_s=float(report.solve_time_s), step_time_s=float(report.step_time_s),
        qp_iterations=int(report.iterations), qp_status=report.status.text(),
        tracking_error_m=float(report.tracking_error_m), cost=float(report.cost),
        pose_fresh=bool(report.pose_fresh), reference_fresh=bool(report.reference_fresh))


class MPCNode(Node):
    def __init__(self):
        super().__init__('mpc')
        s = self.s = declare_settings(self, MPCNodeSettings, on_change=self.on_change)
        from dkmpc_model.models.koopman_model import load_model
        self.model = load_model(s.model)
        self.mpc = KoopmanMPC(self.model, s.mpc_config())
        for text in self.mpc.warnings:
            self.get_logger().warn(text)
        dt = 1.0 / s.control_rate_hz
        self.loop = ControlLoop(self.mpc, dt, s.pose_timeout_s, s.on_pose_timeout, s.reference_lead_s,
                                s.hold_timeout_s, s.delay_source, s.delay_steps, pressure_max_age_for(self.model, dt))
        self.name_text = f"{'dkmpc' if self.model.kind == 'deep' else 'kmpc'} {self.model.model_id}"
        self.cmd_pub = self.create_publisher(PressureCommand, s.command_topic, qos.STREAM_OUT)
        self.status_pub = self.create_publisher(ControllerStatus, s.status_topic, qos.STATUS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.timing = StepTiming(dt)
        self.create_timer(s.diagnostics_period_s, self.publish_diagnostics)
        self.create_subscription(PointStamped, s.tip_topic, self.on_tip, qos.STREAM_IN)
        self.create_subscription(Path, s.reference_topic, self.on_path, qos.LATCHED, raw=True)
        self.create_subscription(PressureState, s.pressure_state_topic, self.on_pressure_state, qos.STREAM_IN)
        if self.get_parameter('use_sim_time').value:
            # on sim time the control tick follows /clock message by message (ticks_due), not an rclpy
            # timer: the timer sees rclpy's depth-1 /clock reader, which merged steps that came close
            # together faster than real time, and each merge lost a tick.  Created after the tip's
            # subscription: a tip and the clock step after it, ready together, are taken in that order.
            self._period_ns, self._next_tick_ns = round(dt * 1e9), None
            self.create_subscription(Clock, topics.CLOCK, self.on_clock, qos.CLOCK_TICKS)
        else:
            self.timer = self.create_timer(dt, self.on_timer)
        self._encoder_seen = False
        self.create_subscription(String, s.model_info_topic, self.on_model_info, qos.LATCHED)
        self._check_timer = self.create_timer(max(s.encoder_check_timeout_s, 0.01), self.check_encoder)
        self._last_word = None
        self.get_logger().info(f'{self.name_text}: H={s.horizon}, solver {s.solver}, '
                               f'{s.control_rate_hz:g} Hz, offset_free={s.offset_free}')

    def on_change(self, new, names):
        """A run-time change (ros2 param set): the QP and the estimator are built here, in the parameter
        callback; the control loop swaps them in at its next tick.  A ValueError refuses the change."""
        t0 = time.perf_counter()
        # built from every change so far (a second change before the next tick includes the first)
        tuning = self.mpc.retune(new.mpc_config()) if set(names) - {'reference_lead_s'} else None
        self.loop.stage(tuning, new.reference_lead_s, names)
        self.s = new
        self.get_logger().info(f'retuned {", ".join(f"{n}={getattr(new, n)}" for n in names)} (built in '
                               f'{(time.perf_counter() - t0) * 1e3:.1f} ms; in use from the next tick)')

    def now_ns(self):
        return self.get_clock().now().nanoseconds

    def check_encoder(self):
        self._check_timer.cancel()
        if not self._encoder_seen:
            self.get_logger().info(f'no encoder model identity on {self.s.model_info_topic}: '
                                   'model id not cross-checked')

    def on_model_info(self, msg):
        self._encoder_seen = True
        try:
            their = json.loads(msg.data).get('model_id', '')
        except (ValueError, AttributeError):
            self.get_logger().warn(f'unreadable model info on {self.s.model_info_topic}: {msg.data[:80]!r}')
            return
        if their != self.model.model_id:
            self.get_logger().warn(f'the encoder serves model {their!r}, this controller uses '
                                   f'{self.model.model_id!r} ({self.s.model})')
        else:
            self.get_logger().info(f'the encoder serves the same model {their}')

    def on_tip(self, msg):
        now = self.now_ns()
        if now == 0:          # use_sim_time before the first /clock: no time to judge freshness by
            return
        if not self.loop.on_pose(cv.stamp_s(msg), cv.point_to_array(msg.point), now * 1e-9):
            why = self.loop.last_implausible or 'non-finite'
            self.get_logger().warn(f'tip pose ignored: {why}', throttle_duration_sec=2.0)

    def on_pressure_state(self, msg):
        before = self.loop.channel_mismatch
        self.loop.on_channels(len(msg.setpoints_kpa), self.s.pressure_state_topic)
        if self.loop.needs_pressure:      # the model's state has the measured pressures
            now = self.now_ns()
            if now and len(msg.pressures_kpa) == self.mpc.n_pressure:
                self.loop.on_pressure(cv.stamp_s(msg), list(msg.pressures_kpa), now * 1e-9)
        if self.loop.channel_mismatch and not before:
            self.get_logger().error(f'no commands sent: {self.loop.channel_mismatch}')

    def on_path(self, raw):
        """The path as bytes (raw subscription): read in place, the lap's poses do not stall the ticks."""
        times, points = cv.path_cdr_to_arrays(raw) or cv.path_to_arrays(deserialize_message(raw, Path))
        try:
            track = ReferenceTrack(times, points) if len(times) else None
        except ValueError as e:
            self.get_logger().error(f'reference path rejected: {e}')
            return
        self.loop.on_reference(track)
        self.get_logger().info('reference cleared' if track is None else
                               f'reference: {len(times)} poses, {track.end - track.start:.1f} s')

    def on_clock(self, msg):
        t_ns = cv.time_to_ns(msg.clock)
        due, self._next_tick_ns = ticks_due(self._next_tick_ns, t_ns, self._period_ns)
        if due:
            self.on_timer(t_ns)

    def on_timer(self, t_ns=None):
        """One control tick at t_ns (default: now)."""
        t_ns = self.now_ns() if t_ns is None else t_ns
        if t_ns == 0:         # use_sim_time before the first /clock
            return
        self.timing.tick(t_ns * 1e-9)
        u, rep = self.loop.tick(t_ns * 1e-9)
        t0 = time.perf_counter()
        if u is not None:
            self.cmd_pub.publish(cv.pressure_command(u, t_ns))
        self.status_pub.publish(controller_status(t_ns, self.name_text, rep))
        self.timing.record(rep, time.perf_counter() - t0)
        status = rep.status
        if status.word != self._last_word:
            if status.word == 'solved':      # two call sites: rclpy fixes a site's severity
                self.get_logger().info(f'status: {status}')
            else:
                self.get_logger().warn(f'status: {status}')
            self._last_word = status.word


    def publish_diagnostics(self):
        t_ns = self.now_ns()
        if t_ns == 0:
            return
        level, message, values = self.timing.summary()
        self.diag_pub.publish(cv.diagnostic_array(f'{self.get_name()}: {STATUS_NAME}', self.name_text, level, message,
                                                  values, t_ns))


def ticks_due(next_ns, t_ns, period_ns):
    """A clock step to t_ns: (whether a control tick is due, the next tick's time).  The first step ticks;
    a tick every period_ns after it, once per step however many periods it spans (a tick is for now, not
    for a past deadline), as an rclpy timer does; a clock that went back (a bag replayed from its start)
    starts again."""
    if next_ns is None or t_ns < next_ns - period_ns:
        return True, t_ns + period_ns
    if t_ns < next_ns:
        return False, next_ns
    return True, next_ns + period_ns * ((t_ns - next_ns) // period_ns + 1)


# what --help says, for users (the module docstring above is for developers)
HELP = """The Koopman MPC controller: it reads the tip (chordata/tip) and the reference path
(dkmpc/reference), and publishes a pressure command (chordata/pressure_cmd) and its status
(dkmpc/status: tracking error, cost, solve time) every 1/control_rate_hz.  Without a fresh pose it
holds the last command for hold_timeout_s, then vents.  -p model:=FILE.npz is required (a model
written by train).  The weights (q, r, r_rate, terminal_weight), the offset-free and observer gains
and reference_lead_s may change while it runs, e.g. ros2 param set /mpc q "[300.0]"; they are in
use from the next tick.  For a model of the paper's state use --params-file config/paper_state.yaml.
"""


def main(args=None):
    return run_node('ros2 run dkmpc_controller mpc', MPCNode, [MPCNodeSettings], HELP, args)


if __name__ == '__main__':
    sys.exit(main())
