"""ROS glue for the reference trajectories: `ros2 run dkmpc_controller reference`.

Publishes the chosen trajectory as a stamped nav_msgs/Path (latched: transient-local), its
pose stamps starting start_delay_s after the node starts; with repeat, the next lap is
published (stamped back to back) when the current one ends.
"""
import sys

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from dkmpc_model.node_main import run_node
from nav_msgs.msg import Path

from . import conversions as conv
from .references import DEFAULTS, make_trajectory

F = FloatingPointRange
PARAMS = {
    'trajectory': ('O', 'O | T | H | U | targets | path of a CSV with columns t,x,y,z', None),
    'size': (0.0, 'letter / square size, m (0: the default for the trajectory)', F(from_value=0.0, to_value=1.0)),
    'centre': ([0.0], 'centre of the figure, m (x, y, z); [0.0]: the default for the trajectory', None),
    'plane': (DEFAULTS['plane'], 'plane of the figure: xy | xz | yz', None),
    'duration': (DEFAULTS['duration'], 'letters: time for the whole stroke, s', F(from_value=0.1, to_value=3600.0)),
    'speed': (0.0, 'letters: speed along the stroke, m/s (0: use duration)', F(from_value=0.0, to_value=1.0)),
    'dwell': (DEFAULTS['dwell'], 'targets: time at each target, s', F(from_value=0.1, to_value=3600.0)),
    'dt': (DEFAULTS['dt'], 'spacing of the path poses, s', F(from_value=0.001, to_value=10.0)),
    'start_delay_s': (2.0, 'the first pose is stamped this long after start, s', F(from_value=0.0, to_value=3600.0)),
    'repeat': (False, 'publish the next lap when one ends', None),
    'frame_id': ('chordata_base', 'frame of the path', None),
    'topic': ('/dkmpc/reference', 'output topic', None),
}


class ReferenceNode(Node):
    def __init__(self):
        super().__init__('reference')
        p = {}
        for name, (default, text, rng) in PARAMS.items():
            desc = ParameterDescriptor(description=text)
            if rng is not None:
                desc.floating_point_range = [rng]
            p[name] = self.declare_parameter(name, default, desc).value
        self.p = p
        self.t, self.xyz = make_trajectory(p['trajectory'], size=p['size'] or None, centre=p['centre'] if len(p['centre']) == 3 else None,
                                           plane=p['plane'], duration=p['duration'],
                                           speed=p['speed'] or None, dwell=p['dwell'], dt=p['dt'])
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub = self.create_publisher(Path, p['topic'], latched)
        self.lap = 0
        self.t0 = self.now() + p['start_delay_s']
        self.publish_lap()
        span = float(self.t[-1] - self.t[0])
        if p['repeat'] and span > 0:
            self.timer = self.create_timer(0.1, self.maybe_next_lap)

    def now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def lap_start(self):
        return self.t0 + self.lap * (float(self.t[-1]) + self.p['dt'])

    def publish_lap(self):
        t_abs = self.lap_start() + self.t
        self.pub.publish(conv.track_to_path(t_abs, self.xyz, self.p['frame_id'], self.now()))
        lo, hi = self.xyz.min(axis=0), self.xyz.max(axis=0)
        self.get_logger().info(
            f"trajectory {self.p['trajectory']!r} lap {self.lap}: {len(self.t)} poses over {self.t[-1]:.1f} s, "
            f'starting in {t_abs[0] - self.now():.1f} s, x {lo[0]:.3f}..{hi[0]:.3f} y {lo[1]:.3f}..{hi[1]:.3f} '
            f'z {lo[2]:.3f}..{hi[2]:.3f} m')

    def maybe_next_lap(self):
        if self.now() >= self.lap_start() + float(self.t[-1]):
            self.lap += 1
            self.publish_lap()


def main(args=None):
    return run_node('reference', ReferenceNode, args)


if __name__ == '__main__':
    sys.exit(main())
