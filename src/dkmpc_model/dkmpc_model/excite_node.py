"""`ros2 run dkmpc_model excite`: publish randomised PressureCommands, then leave the final pressure.

ROS glue only; the schedule is dkmpc_model.excitation.  Parameters: config/excite.yaml.
"""
import signal
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from dkmpc_model.excitation import Excitation, ExcitationConfig, ExcitationError



def P(name, default, description, lo=None, hi=None, unit=''):
    return (name, default, description, lo, hi, unit)


def declare_parameters(node, specs):
    """Declare the whole set (with descriptions and ranges) and return {name: value}."""
    for name, default, text, lo, hi, unit in specs:
        desc = ParameterDescriptor(description=text + (f' [{unit}]' if unit else ''))
        if lo is not None and isinstance(default, int) and not isinstance(default, bool):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        elif lo is not None and isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                            step=0.0)]
        elif isinstance(default, list):
            desc.dynamic_typing = True        # a list, or one number for every channel
            if lo is not None:
                desc.additional_constraints = f'each value in [{lo}, {hi}]'
        node.declare_parameter(name, default, desc)
    return {name: node.get_parameter(name).value for name, *_ in specs}


COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)

PARAMS = [
    P('command_topic', '/chordata/pressure_cmd', 'topic the PressureCommands go to'),
    P('seed', 0, 'seed of the random schedule', 0, 2**31 - 1),
    P('n_channels', 9, 'number of pressure channels', 1, 64),
    P('lower_kpa', [0.0], 'lowest level per channel (one value: all channels)', -100.0, 1000.0, 'kPa'),
    P('upper_kpa', [40.0], 'highest level per channel (one value: all channels)', -100.0, 1000.0, 'kPa'),
    P('hold_min_s', 0.3, 'shortest time a level is held', 0.001, 3600.0, 's'),
    P('hold_max_s', 2.0, 'longest time a level is held', 0.001, 3600.0, 's'),
    P('mode', 'step', 'how levels change: step | ramp | smooth (half cosine)'),
    P('transition_s', 0.3, 'ramp / smooth transition time (<= hold_min_s)', 0.0, 3600.0, 's'),
    P('independent', True, 'channels switch at their own random times (false: all together)'),
    P('rate_hz', 20.0, 'command publish rate', 0.1, 1000.0, 'Hz'),
    P('duration_s', 60.0, 'stop after this long (0: no limit)', 0.0, 1e7, 's'),
    P('count', 0, 'stop after this many commands (0: no limit)', 0, 2**31 - 1),
    P('final_kpa', [0.0], 'pressure left on the valves at the end (one value: all channels)',
      -100.0, 1000.0, 'kPa'),
    P('final_repeats', 5, 'times the final command is sent (at rate_hz)', 1, 1000),
    P('wait_for_subscriber_s', 10.0, 'wait up to this long for a subscriber before starting '
      '(0: start at once)', 0.0, 3600.0, 's'),
]
EXC_FIELDS = [f for f in ExcitationConfig.__dataclass_fields__]


class ExciteNode(Node):
    def __init__(self):
        super().__init__('excite')
        self.p = declare_parameters(self, PARAMS)
        try:
            self.excitation = Excitation(ExcitationConfig.from_dict(
                {k: self.p[k] for k in EXC_FIELDS}, where='excite parameters'))
        except ExcitationError as err:
            raise SystemExit(f'excite: {err}') from None
        from dkmpc_msgs.msg import PressureCommand
        self._msg_type = PressureCommand
        self.pub = self.create_publisher(PressureCommand, self.p['command_topic'], COMMAND_QOS)
        self.limit = self.excitation.n_commands()
        self.k = 0
        self.finals_left = None
        self.done = False
        self.t_start = None
        self.wait_until = time.monotonic() + self.p['wait_for_subscriber_s']
        self.timer = self.create_timer(self.excitation.period, self._tick)
        lim = 'no limit' if self.limit is None else f'{self.limit} commands'
        self.get_logger().info(f"exciting {self.excitation.n} channels on {self.p['command_topic']} at "
                               f"{self.p['rate_hz']:g} Hz, {self.p['mode']} levels in "
                               f"[{min(self.excitation.lo):g}, {max(self.excitation.hi):g}] kPa, seed "
                               f"{self.p['seed']}, {lim}")

    def _publish(self, pressures):
        msg = self._msg_type()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.pressures_kpa = [float(v) for v in pressures]
        self.pub.publish(msg)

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
            self.finals_left = int(self.p['final_repeats'])


def main(args=None):
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.append(signum))
    node = None
    try:
        node = ExciteNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not node.done and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            if stop and node.finals_left is None:
                node.finish('stopped by signal')
                node.finals_left = min(node.finals_left, 2)
                node.timer.cancel()
                for _ in range(node.finals_left):      # the final pressure, at once
                    node._publish(node.excitation.final())
                node.done = True
        if node.done:
            time.sleep(0.2)          # let reliable DDS deliver the last commands
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
