"""`ros2 run dkmpc_model excite`: publish randomised PressureCommands, then leave the final pressure.

ROS glue only; the schedule is dkmpc_model.data.excitation, the parameters ExciteSettings there
(config/excite.yaml holds the defaults).  Waits for a subscriber (wait_for_subscriber_s), excites
for duration_s or count commands, then sends final_kpa final_repeats times.  SIGINT / SIGTERM end
it early with the final pressure; stopped before it began, it sends nothing at all.  It exits once
every matched subscriber has acknowledged its commands (at most 2 s).
"""
import signal
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from dkmpc_common import conversions as cv
from dkmpc_model.data.excitation import Excitation, ExciteSettings
from dkmpc_msgs.msg import PressureCommand
from dkmpc_ros import qos
from dkmpc_ros.node_main import run_node
from dkmpc_ros.params import declare_settings


class ExciteNode(Node):
    def __init__(self):
        super().__init__('excite')
        s = self.s = declare_settings(self, ExciteSettings)
        self.excitation = Excitation(s.excitation_config())
        self.pub = self.create_publisher(PressureCommand, s.command_topic, qos.STREAM_OUT)
        self.limit = self.excitation.n_commands()
        self.k = 0
        self.finals_left = None
        self.done = False
        self.t_start = None
        self.wait_until = time.monotonic() + s.wait_for_subscriber_s
        self.timer = self.create_timer(self.excitation.period, self._tick)
        lim = 'no limit' if self.limit is None else f'{self.limit} commands'
        self.get_logger().info(f'exciting {self.excitation.n} channels on {s.command_topic} at {s.rate_hz:g} Hz, '
                               f'{s.mode} levels in [{min(self.excitation.lo):g}, {max(self.excitation.hi):g}] '
                               f'kPa, seed {s.seed}, {lim}')

    def _publish(self, pressures):
        self.pub.publish(cv.pressure_command(pressures, self.get_clock().now().nanoseconds))

    def _tick(self):
        if self.finals_left is not None:
            self._publish(self.excitation.final())
            self.finals_left -= 1
            if self.finals_left <= 0:
                self.done = True
            return
        if self.t_start is None:
            if self.pub.get_subscription_count() == 0 and time.monotonic() < self.wait_until:
                return
            self.t_start = time.monotonic()
        if self.limit is not None and self.k >= self.limit:
            self.finish('done')
            return
        # the k-th command of the schedule (level at k / rate_hz s after the start)
        self._publish(self.excitation.command(self.k))
        self.k += 1

    def finish(self, why):
        if self.finals_left is None:
            self.get_logger().info(f'{why} after {self.k} commands; leaving the valves at '
                                   f'{self.excitation.final().tolist()} kPa')
            self.finals_left = self.s.final_repeats

    def run(self):
        """Spin until the schedule and its final commands are out; a signal ends it early."""
        stop = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda signum, frame: stop.append(signum))
        executor = SingleThreadedExecutor()
        executor.add_node(self)
        while not self.done and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            if stop and self.finals_left is None:
                self.timer.cancel()
                self.done = True
                if self.t_start is None:    # never began: leave whatever else commands the valves alone
                    self.get_logger().info('stopped by signal before it began: nothing sent')
                    return
                self.finish('stopped by signal')
                for _ in range(min(self.finals_left, 2)):      # the final pressure, at once
                    self._publish(self.excitation.final())
        # every command delivered before exit: wait until each matched (reliable) subscriber has
        # acknowledged them all, at most 2 s
        self.pub.wait_for_all_acked(Duration(seconds=2.0))


# what --help says, for users (the module docstring above is for developers)
HELP = """Random excitation for recording training data, published on chordata/pressure_cmd for
duration_s (or count commands), then final_kpa: signal random (every channel holds a random pressure
for a random time, the paper's), multiscale, multisine or mix (see signal below).  Run record beside it.  It waits for a subscriber (the valves or the sim) first; Ctrl-C ends it early
with the final pressure.  upper_kpa cannot exceed rated_max_kpa.
"""


def main(args=None):
    return run_node('ros2 run dkmpc_model excite', ExciteNode, [ExciteSettings], HELP, args,
                    signal_handler_options=SignalHandlerOptions.NO)


if __name__ == '__main__':
    sys.exit(main())
