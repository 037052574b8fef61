"""ROS 2 node `sim`: the Chordata simulator on the same topics as the real drivers (glue only).

Subscribes the pressure commands, publishes the tracked tip at the tracker rate (nothing for a
dropped frame), the pressure state, /diagnostics, optionally /clock (real_time_factor > 1: the
others run with use_sim_time:=true) and a MarkerArray of the backbone.  The physics is
chordata_sim.simulator.Simulator; the parameters are SimNodeSettings below and the physical ones
SimConfig's documented fields, declared through dkmpc_ros (dkmpc_ros.params); config/sim.yaml holds the defaults.
"""
import math
import sys
import time
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from visualization_msgs.msg import MarkerArray

from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_common.settings import param
from dkmpc_msgs.msg import PressureCommand, PressureState
from dkmpc_ros import qos
from dkmpc_ros.node_main import run_node
from dkmpc_ros.params import declare_settings

from .config import SimConfig
from .simulator import PLANTS, Simulator

NAME = 'chordata_sim: simulator'


@dataclass
class SimNodeSettings:
    plant: str = param('pcc', 'the mechanics: pcc (piecewise constant curvature, chordata_sim\'s own model) or '
                       'rod (a Cosserat rod in PyElastica; the same pneumatics and tracker, the rod.* '
                       'parameters; its first start compiles for 30-90 s)', choices=PLANTS)
    seed: int = param(0, 'seeds every noise source (tracker noise, dropouts, pressure sensors)', lo=0, hi=2**31 - 1)
    config_file: str = param('', 'optional SimConfig YAML whose values replace the built-in defaults; the '
                             'section.name parameters still override it')
    real_time_factor: float = param(1.0, 'simulated seconds per wall second; above 1 the node publishes /clock '
                                    '(run the other nodes with use_sim_time:=true)', lo=0.05, hi=200.0)
    publish_markers: bool = param(False, 'publish a visualization_msgs/MarkerArray of the backbone')
    frame_id: str = param('chordata_base', 'frame of the tip and the markers')
    tip_topic: str = param(topics.TIP, 'geometry_msgs/PointStamped out (sensor QoS)')
    command_topic: str = param(topics.PRESSURE_CMD, 'dkmpc_msgs/PressureCommand in (command QoS)')
    state_topic: str = param(topics.PRESSURE_STATE, 'dkmpc_msgs/PressureState out, one per tracker period')
    marker_topic: str = param(topics.BACKBONE, 'visualization_msgs/MarkerArray out')
    diagnostics_period_s: float = param(1.0, 'wall seconds between /diagnostics messages', lo=0.05, hi=60.0,
                                        unit='s')


MAX_CHUNK_S = 0.5   # the most simulated time one tick advances (keeps callbacks short)
QUANTUM_S = 0.005   # simulated time advances in steps of 5 ms
MAX_TICK_S = 0.01   # a sample goes out within ~10 ms of its delivery time
MIN_TICK_S = 0.0005
# the most tracker periods one tick publishes: as many as a /clock reader that acts on each (qos.CLOCK_TICKS) keeps
CLOCK_BURST = qos.CLOCK_TICKS.depth


def clock_steps_ns(clock_ns, sim_ns, period_ns):
    """The simulated times a tick publishes on /clock after clock_ns (< 0: none yet), oldest first.

    /clock moves by whole tracker periods, each period once, on the tracker's grid: a node that acts on
    each step (the mpc on sim time, reading /clock at depth 20) ticks once per period.  A clock that
    moved by the ticks' 45-55 ms lost a control tick whenever one step spanned two 50 ms deadlines
    (19.05 commands per simulated second at factor 10 instead of 20).  A tick that comes late publishes
    the periods it missed, one message each (at most CLOCK_BURST; beyond, the latest)."""
    period_start = sim_ns - sim_ns % period_ns
    if clock_ns < 0:
        return [period_start]
    first = max(clock_ns + period_ns, period_start - (CLOCK_BURST - 1) * period_ns)
    return list(range(first, period_start + 1, period_ns))


def stream_qos(tracker_rate_hz, rtf):
    """The tip's and the pressure state's writers: a second of wall-clock history at the rate they are
    written, rtf times the tracker's above real time (STREAM_OUT's 20 samples were 0.1 s at factor 10,
    too short for a loaded recorder's repair: qos.stream_out)."""
    return qos.stream_out(tracker_rate_hz * max(1.0, rtf))


def tick_period_s(tracker_period_s, rtf):
    """Wall seconds between ticks: at most MAX_TICK_S, and above real time a whole fraction of a tracker
    period's wall time, so that each period starts between the same two ticks of its cycle."""
    if rtf <= 1.0:
        return MAX_TICK_S
    period_wall = tracker_period_s / rtf
    return max(period_wall / math.ceil(period_wall / MAX_TICK_S - 1e-9), MIN_TICK_S)


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__('chordata_sim', **kwargs)
        p = self.p = declare_settings(self, SimNodeSettings, last=False)
        base = SimConfig.from_yaml(p.config_file) if p.config_file else SimConfig()
        self.cfg = declare_settings(self, SimConfig, defaults=base).validate('chordata_sim')
        self.sim = Simulator(self.cfg, seed=p.seed, plant=p.plant)
        self.rtf = p.real_time_factor
        self.frame = p.frame_id
        self.epoch_ns = time.time_ns()           # ROS time of sim.t = 0
        self.published = 0
        self.next_state_ns = 0
        self.clock_ns = -1                       # simulated time last published on /clock
        self.good_commands = 0
        self.last_reject = ''
        self.status = 'vented: no command yet'
        stream = stream_qos(self.cfg.tracker.rate_hz, self.rtf)
        self.pub_tip = self.create_publisher(PointStamped, p.tip_topic, stream)
        self.pub_state = self.create_publisher(PressureState, p.state_topic, stream)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, CLOCK_BURST) if self.rtf > 1.0 else None
        self.pub_markers = self.create_publisher(MarkerArray, p.marker_topic, 1) if p.publish_markers else None
        self.create_subscription(PressureCommand, p.command_topic, self.on_command, qos.STREAM_IN)
        tick_s = tick_period_s(self.sim.tracker_period, self.rtf)
        self.create_timer(tick_s, self.tick)
        # sim.t = 0 half a tick after the timer starts: the tracker periods, on which /clock moves (tick),
        # then fall mid-way between two ticks, and a tick late or early by less than half a tick still
        # publishes each period once
        self.wall0 = time.monotonic() + 0.5 * tick_s
        self.diag_last = (time.monotonic(), 0.0)
        self.create_timer(p.diagnostics_period_s, self.publish_diagnostics)
        modes = '' if p.plant == 'rod' else \
            f'; modes {", ".join(f"{f:.1f}" for f in self.sim.plant.mode_freqs_hz[::2])} Hz'
        self.get_logger().info(
            f'simulating Chordata, plant {p.plant} (seed {p.seed}, tracker {self.cfg.tracker.rate_hz:g} Hz, '
            f'real-time factor {self.rtf:g}, payload {self.cfg.arm.payload_kg:g} kg){modes}')

    def ros_ns(self, sim_t):
        """ROS time (ns) of simulated time sim_t (s)."""
        return self.epoch_ns + cv.to_ns(sim_t)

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
            self.pub_tip.publish(cv.point_stamped(s.position, self.ros_ns(s.stamp), self.frame))
            self.published += 1

    def tick(self):
        self.catch_up()
        if not self.context.ok():
            return
        t_ns = cv.to_ns(self.sim.t)
        now = self.epoch_ns + t_ns
        period_start_ns = t_ns - t_ns % self.sim.period_ns
        if self.pub_clock is not None:
            for clock_ns in clock_steps_ns(self.clock_ns, t_ns, self.sim.period_ns):
                self.pub_clock.publish(cv.clock(self.epoch_ns + clock_ns))
                self.clock_ns = clock_ns
        if t_ns >= self.next_state_ns:           # one state per tracker period, on the periods' grid
            self.next_state_ns = period_start_ns + self.sim.period_ns
            self.pub_state.publish(cv.pressure_state(self.sim.pressures_kpa(), self.sim.setpoints_kpa(), now,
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
            self.get_logger().warn(f'rejected a command on {self.p.command_topic}: {e}; '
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
        level, message = cv.OK, 'ok'
        if st['rejected']:
            level, message = cv.WARN, f'{st["rejected"]} rejected command(s); last: {self.last_reject}'
        if achieved < 0.8 * self.rtf:
            level = cv.WARN
            message = f'falling behind: real-time factor {achieved:.2f} of {self.rtf:g}; ' + message
        values = dict(frames=st['frames'], dropouts=st['dropouts'], published=self.published,
                      commands=st['commands'], rejected=st['rejected'], clamped=st['clamped'],
                      clamped_channels=st['clamped_channels'], sim_time_s=f'{self.sim.t:.3f}',
                      real_time_factor=f'{achieved:.3f}', real_time_factor_target=self.rtf,
                      seed=self.p.seed, plant=self.p.plant, last_rejected=self.last_reject)
        self.pub_diag.publish(cv.diagnostic_array(NAME, 'chordata_sim', level, message, values,
                                                  self.ros_ns(self.sim.t)))


# what --help says, for users (the module docstring above is for developers)
HELP = """The simulated Chordata arm, on the same topics as the real drivers: it takes pressure commands on
chordata/pressure_cmd and publishes the tracked tip (chordata/tip, 20 Hz, metres), the pressure
state and /diagnostics.  plant:=rod simulates a Cosserat rod instead of the PCC model (its first
start compiles for 1-1.5 min).  real_time_factor > 1 runs faster than real time and publishes
/clock: start the other nodes with -p use_sim_time:=true.  Every physical parameter is
section.name (arm.payload_kg, tracker.dropout_rate, ...); defaults in config/sim.yaml.
"""


def main(args=None):
    return run_node('ros2 run chordata_sim sim', SimNode, [SimNodeSettings, SimConfig], HELP, args)


if __name__ == '__main__':
    sys.exit(main())
