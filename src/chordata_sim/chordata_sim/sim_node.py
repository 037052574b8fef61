"""ROS 2 node `sim`: the Chordata simulator on the same topics as the real drivers (glue only).

Subscribes the pressure commands, publishes the tracked tip at the tracker rate (nothing for a
dropped frame), the pressure state, /diagnostics, optionally /clock (real_time_factor > 1: the
others run with use_sim_time:=true) and a MarkerArray of the backbone.  The physics is
chordata_sim.simulator.Simulator; every parameter is declared once below (physical ones from
SimConfig's documented fields) and is loadable from config/sim.yaml.
"""
import math
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import MarkerArray

from dkmpc_msgs.msg import PressureCommand, PressureState

from . import conversions as cv
from .config import ConfigError, SimConfig, flat_parameters
from .simulator import Simulator

NAME = 'chordata_sim: simulator'
# name: (default, description, (lo, hi) or None)
NODE_PARAMS = {
    'seed': (0, 'seeds every noise source (tracker noise, dropouts, pressure sensors)', (0, 2**31 - 1)),
    'config_file': ('', 'optional SimConfig YAML whose values replace the built-in defaults; the '
                    'section.name parameters below still override it', None),
    'real_time_factor': (1.0, 'simulated seconds per wall second; above 1 the node publishes /clock '
                         '(run the other nodes with use_sim_time:=true)', (0.05, 200.0)),
    'publish_markers': (False, 'publish a visualization_msgs/MarkerArray of the backbone', None),
    'frame_id': ('chordata_base', 'frame of the tip and the markers', None),
    'tip_topic': ('/chordata/tip', 'geometry_msgs/PointStamped out (best effort)', None),
    'command_topic': ('/chordata/pressure_cmd', 'dkmpc_msgs/PressureCommand in (reliable)', None),
    'state_topic': ('/chordata/pressure_state', 'dkmpc_msgs/PressureState out, one per tracker period', None),
    'marker_topic': ('/chordata/backbone', 'visualization_msgs/MarkerArray out', None),
    'diagnostics_period_s': (1.0, 'wall seconds between /diagnostics messages', (0.05, 60.0)),
}
MAX_CHUNK_S = 0.5   # the most simulated time one tick advances (keeps callbacks short)
QUANTUM_S = 0.005   # simulated time advances in steps of 5 ms


def _descriptor(desc, rng, read_only=True, numeric=False):
    # numeric: 1 is as good as 1.0 (SimConfig validates types and ranges itself)
    d = ParameterDescriptor(description=desc, read_only=read_only, dynamic_typing=numeric)
    if rng is not None and isinstance(rng[0], int):
        d.integer_range = [IntegerRange(from_value=rng[0], to_value=rng[1], step=1)]
    elif rng is not None and rng[0] is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(rng[0]), to_value=float(rng[1]))]
    return d


class SimNode(Node):
    def __init__(self):
        super().__init__('chordata_sim')
        p = {k: self.declare_parameter(k, v[0], _descriptor(v[1], v[2])).value for k, v in NODE_PARAMS.items()}
        base = SimConfig.from_yaml(p['config_file']) if p['config_file'] else SimConfig()
        flat = {}
        for name, value, desc, lo, hi, is_list in flat_parameters(base):
            rng = None if is_list else (lo, hi)
            flat[name] = self.declare_parameter(name, value, _descriptor(desc, rng, numeric=True)).value
        self.cfg = base.with_overrides({k: list(v) if isinstance(v, (list, tuple)) or hasattr(v, 'tolist')
                                        else v for k, v in flat.items()})
        self.p = p
        self.sim = Simulator(self.cfg, seed=int(p['seed']))
        self.rtf = float(p['real_time_factor'])
        self.frame = p['frame_id']
        self.epoch = time.time()                 # ROS time (s) of sim.t = 0
        self.wall0 = time.monotonic()
        self.published = 0
        self.next_state_s = 0.0
        self.good_commands = 0
        self.last_reject = ''
        self.status = 'vented: no command yet'
        self.pub_tip = self.create_publisher(PointStamped, p['tip_topic'], qos_profile_sensor_data)
        self.pub_state = self.create_publisher(PressureState, p['state_topic'], qos_profile_sensor_data)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.pub_clock = self.create_publisher(Clock, '/clock', 10) if self.rtf > 1.0 else None
        self.pub_markers = (self.create_publisher(MarkerArray, p['marker_topic'], 1)
                            if p['publish_markers'] else None)
        cmd_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(PressureCommand, p['command_topic'], self.on_command, cmd_qos)
        # tick often enough that a sample goes out within ~10 ms of its delivery time
        self.create_timer(max(min(0.01, self.sim.tracker_period / self.rtf), 0.0005), self.tick)
        self.diag_last = (time.monotonic(), 0.0)
        self.create_timer(float(p['diagnostics_period_s']), self.publish_diagnostics)
        self.get_logger().info(
            f'simulating Chordata (seed {p["seed"]}, tracker {self.cfg.tracker.rate_hz:g} Hz, '
            f'real-time factor {self.rtf:g}, payload {self.cfg.arm.payload_kg:g} kg); modes '
            f'{", ".join(f"{f:.1f}" for f in self.sim.plant.mode_freqs_hz[::2])} Hz')

    # -- time ----------------------------------------------------------------------------------
    def catch_up(self):
        """Advance the simulation to the present and publish what the tracker delivered."""
        if not self.context.ok():                # shutting down (SIGINT/SIGTERM)
            return
        target = (time.monotonic() - self.wall0) * self.rtf
        # whole multiples of QUANTUM_S: the core then reuses a few cached discretisations
        dt = min(math.floor((target - self.sim.t) / QUANTUM_S + 1e-9) * QUANTUM_S, MAX_CHUNK_S)
        if dt <= 0:
            return
        for s in self.sim.advance(dt):
            self.pub_tip.publish(cv.point_stamped(s.position, self.epoch + s.stamp, self.frame))
            self.published += 1

    def tick(self):
        self.catch_up()
        if not self.context.ok():
            return
        now = self.epoch + self.sim.t
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=cv.s_to_time(now)))
        if self.sim.t + 1e-9 >= self.next_state_s:
            self.next_state_s = self.sim.t + self.sim.tracker_period
            self.pub_state.publish(cv.pressure_state(now, self.sim.pressures_kpa(), self.sim.setpoints_kpa(),
                                                     self.good_commands == 0, self.status))
            if self.pub_markers is not None:
                self.pub_markers.publish(cv.backbone_markers(self.sim.backbone(), now, self.frame))

    # -- commands ------------------------------------------------------------------------------
    def on_command(self, msg):
        self.catch_up()                          # the command acts from the present on
        try:
            before = self.sim.stats['clamped_channels']
            self.sim.command(cv.command_to_array(msg))
        except ValueError as e:
            self.last_reject = str(e)
            self.status = f'rejected: {e} (keeping the last good command)'
            self.get_logger().warn(f'rejected a command on {self.p["command_topic"]}: {e}; '
                                   f'the last good command stays in effect', throttle_duration_sec=2.0)
            return
        self.good_commands += 1
        n = self.sim.stats['clamped_channels'] - before
        self.status = f'ok (clamped {n} channels)' if n else 'ok'

    # -- diagnostics ---------------------------------------------------------------------------
    def publish_diagnostics(self):
        now_w = time.monotonic()
        last_w, last_t = self.diag_last
        achieved = (self.sim.t - last_t) / max(now_w - last_w, 1e-9)
        self.diag_last = (now_w, self.sim.t)
        st = self.sim.stats
        level, message = DiagnosticStatus.OK, 'ok'
        if st['rejected']:
            level, message = DiagnosticStatus.WARN, f'{st["rejected"]} rejected command(s); last: {self.last_reject}'
        if achieved < 0.8 * self.rtf:
            level = DiagnosticStatus.WARN
            message = f'falling behind: real-time factor {achieved:.2f} of {self.rtf:g}; ' + message
        values = dict(frames=st['frames'], dropouts=st['dropouts'], published=self.published,
                      commands=st['commands'], rejected=st['rejected'], clamped=st['clamped'],
                      clamped_channels=st['clamped_channels'], sim_time_s=f'{self.sim.t:.3f}',
                      real_time_factor=f'{achieved:.3f}', real_time_factor_target=self.rtf,
                      seed=self.p['seed'], last_rejected=self.last_reject)
        self.pub_diag.publish(cv.diagnostic_array(self.epoch + self.sim.t, NAME, 'chordata_sim',
                                                  level, message, values))


def main(args=None):
    rclpy.init(args=args)
    node = None
    try:
        node = SimNode()
        rclpy.spin(node)
    except (ConfigError, ParameterException) as e:
        print(f'chordata_sim: bad parameters: {e}', flush=True)
        raise SystemExit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
