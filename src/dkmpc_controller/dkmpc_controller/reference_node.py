"""ROS glue for the reference trajectories: `ros2 run dkmpc_controller reference`.

Publishes the chosen trajectory as a stamped nav_msgs/Path (latched), its pose stamps starting
start_delay_s after the node starts; with repeat, the next lap is published (stamped back to back)
when the current one ends.  A path outside the plausible volume (a CSV in millimetres read as
metres) is refused at start; one that leaves the model's training range (the encoder's latched
/dkmpc/model_info) is warned about.  Parameters: ReferenceSettings (settings.py; config/reference.yaml).
"""
import json
import sys

import numpy as np
from nav_msgs.msg import Path
from rclpy.node import Node
from std_msgs.msg import String

from dkmpc_common import conversions as cv
from dkmpc_ros import qos
from dkmpc_ros.node_main import run_node
from dkmpc_ros.params import declare_settings

from .settings import ReferenceSettings
from .trajectories import check_plausible, excursion, make_trajectory


class ReferenceNode(Node):
    def __init__(self, **kwargs):
        super().__init__('reference', **kwargs)
        s = self.s = declare_settings(self, ReferenceSettings, on_change=self.on_change)
        self.t, self.xyz = self.path_of(s)
        self.pub = self.create_publisher(Path, s.topic, qos.LATCHED)
        self.create_subscription(String, s.model_info_topic, self.on_model_info, qos.LATCHED)
        self.lap, self.t0, self.timer = 0, None, None
        # with use_sim_time the clock reads 0 until the first /clock: the laps are stamped from the first
        # time the clock runs (stamped from 0 they lay decades in the past, and every tick then published
        # another lap to catch up: a flood of 500-pose paths that starved the mpc's timer)
        self._wait = None
        if not self.start():
            self._wait = self.create_timer(0.05, self.start)

    @staticmethod
    def path_of(s):
        """(t, xyz) of the settings' trajectory; ValueError for one that cannot be made or leaves the box."""
        t, xyz = make_trajectory(s.trajectory, size=s.size or None, centre=s.centre if len(s.centre) == 3 else None,
                                 plane=s.plane, duration=s.duration_s, speed=s.speed or None, dwell=s.dwell, dt=s.dt)
        check_plausible(xyz, s.plausible.min_m, s.plausible.max_m, f'trajectory {s.trajectory!r}')
        return t, xyz

    def on_change(self, new, names):
        """A trajectory setting changed (ros2 param set): the new path from now + start_delay_s, lap 0.  A
        path that cannot be made or leaves the box is refused (ValueError) and the running one stays."""
        t, xyz = self.path_of(new)
        self.s, self.t, self.xyz = new, t, xyz
        self.get_logger().info(f'changed {", ".join(f"{n}={getattr(new, n)}" for n in names)}: a new path')
        if self.t0 is None:          # not started yet (use_sim_time, no /clock): start() publishes it
            return
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        self.lap, self.t0 = 0, self.now() + new.start_delay_s
        self.publish_lap()
        self._repeat()

    def _repeat(self):
        if self.s.repeat and float(self.t[-1] - self.t[0]) > 0:
            self.timer = self.create_timer(0.1, self.maybe_next_lap)

    def start(self):
        now = self.now()
        if now <= 0.0:
            return False
        if self._wait is not None:
            self.destroy_timer(self._wait)
            self._wait = None
        self.t0 = now + self.s.start_delay_s
        self.publish_lap()
        self._repeat()
        return True

    def now(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def lap_length(self):
        return float(self.t[-1]) + self.s.dt

    def lap_start(self):
        return self.t0 + self.lap * self.lap_length()

    def publish_lap(self):
        t_abs = self.lap_start() + self.t
        self.pub.publish(cv.path(t_abs, self.xyz, self.get_clock().now().nanoseconds, self.s.frame_id))
        lo, hi = self.xyz.min(axis=0), self.xyz.max(axis=0)
        self.get_logger().info(
            f'trajectory {self.s.trajectory!r} lap {self.lap}: {len(self.t)} poses over {self.t[-1]:.1f} s, '
            f'starting in {t_abs[0] - self.now():.1f} s, x {lo[0]:.3f}..{hi[0]:.3f} y {lo[1]:.3f}..{hi[1]:.3f} '
            f'z {lo[2]:.3f}..{hi[2]:.3f} m')

    def on_model_info(self, msg):
        try:
            info = json.loads(msg.data)
            rng = info['tip_range_m']
            out = excursion(self.xyz, rng['lo'], rng['hi'])
        except (ValueError, KeyError, TypeError):
            return                     # no model loaded, or an encoder without the range: nothing to check
        if np.any(out > 0):
            self.get_logger().warn(
                f"trajectory {self.s.trajectory!r} leaves model {info.get('model_id', '?')}'s training range of "
                f"the tip by up to {', '.join(f'{a} {v * 1e3:.1f} mm' for a, v in zip('xyz', out) if v > 0)}: "
                'the controller cannot be trusted there')

    def maybe_next_lap(self):
        now = self.now()
        if now >= self.lap_start() + float(self.t[-1]):
            # the next lap, or (the clock jumped ahead, or the node was starved) the one under way now:
            # one path per lap, never a burst of laps already past
            due = int((now - self.t0) // self.lap_length())
            if due > self.lap + 1:
                self.get_logger().warn(f'the clock jumped {due - self.lap - 1} laps ahead: skipping to lap {due}')
            self.lap = max(self.lap + 1, due)
            self.publish_lap()


# what --help says, for users (the module docstring above is for developers)
HELP = """Publishes a reference trajectory for the mpc, latched on dkmpc/reference: each pose stamped with
the time the tip should be there.  trajectory: the letters O, T, H, U, targets (set-points on a
square), circle, figure8, steps (set-point steps), or a CSV file with columns t,x,y,z (s, m).  A path
outside plausible.min_m..plausible.max_m (a CSV in millimetres) is refused.  The trajectory's
settings may change while it runs (ros2 param set /reference trajectory T): the new path starts
start_delay_s later.
"""


def main(args=None):
    return run_node('ros2 run dkmpc_controller reference', ReferenceNode, [ReferenceSettings], HELP, args)


if __name__ == '__main__':
    sys.exit(main())
