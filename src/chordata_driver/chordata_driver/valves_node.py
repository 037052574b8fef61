"""ROS glue for the valve driver: `ros2 run chordata_driver valves --ros-args --params-file valves.yaml`.

A lifecycle node: configure opens the transport (and vents), activate enables output, deactivate,
error and shutdown vent every channel to 0 kPa.  autostart:=true configures and activates at
start.  While active, every 1/rate_hz it writes the safety core's setpoints (validated, clamped,
rate-limited, watchdog) to the device and publishes /chordata/pressure_state; /diagnostics
counts rejections, clamps, watchdog trips and link errors.
"""
import sys

import rclpy
from rclpy.utilities import remove_ros_args
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from chordata_driver import conversions as conv
from chordata_driver import ros_params
from chordata_driver.settings import VALVE_PARAMS, parse_cli, build_valves
from dkmpc_msgs.msg import PressureCommand, PressureState

DIAG_NAME = 'chordata_driver: valves'
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.RELIABLE)


class ValvesNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__('valves', **kwargs)
        ros_params.declare(self, VALVE_PARAMS)
        self.driver = None
        self._handles = []
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(ros_params.values(self, VALVE_PARAMS)['diagnostics_period_s'],
                          self.publish_diagnostics)

    def now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    # -- lifecycle -----------------------------------------------------------------------------
    def on_configure(self, state):
        p = ros_params.values(self, VALVE_PARAMS)
        try:
            driver = build_valves(p)
            driver.open()
        except Exception as e:
            self.get_logger().error(f'configure failed: {e}')
            return TransitionCallbackReturn.FAILURE
        self.driver, self.p = driver, p
        self._handles = [
            self.create_subscription(PressureCommand, p['command_topic'], self.on_command, COMMAND_QOS),
            self.create_publisher(PressureState, p['state_topic'], qos_profile_sensor_data),
            self.create_timer(1.0 / p['rate_hz'], self.on_tick),
        ]
        self.state_pub = self._handles[1]
        self.get_logger().info(f'configured: backend {p["backend"]}, {driver.core.n_channels} channels, '
                               f'limits {driver.core.limits.lo_kpa.min():g}-{driver.core.limits.hi_kpa.max():g} kPa')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        self.driver.activate()
        self.get_logger().info('active: output enabled')
        return super().on_activate(state)

    def on_deactivate(self, state):
        self.driver.deactivate('deactivated')
        self.get_logger().info('deactivated: vented')
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        self._release('cleaned up')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        self._release('shutdown')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state):
        self.get_logger().error('error: venting')
        self._release('error')
        return TransitionCallbackReturn.SUCCESS

    def _release(self, reason):
        if self.driver is not None:
            self.driver.close(reason)           # vents, then closes the device
            self.publish_state(self.driver.tick(self.now_s()))
        for h in self._handles:
            if hasattr(h, 'cancel'):
                h.cancel()
                self.destroy_timer(h)
            elif hasattr(h, 'publish'):
                self.destroy_publisher(h)
            else:
                self.destroy_subscription(h)
        self._handles = []

    # -- data ----------------------------------------------------------------------------------
    def on_command(self, msg):
        verdict = self.driver.command(conv.command_to_array(msg), self.now_s())
        if not verdict.accepted:
            self.get_logger().warn(verdict.reason, throttle_duration_sec=2.0)
        elif self.p['write_on_command']:
            self.on_tick()

    def on_tick(self):
        self.publish_state(self.driver.tick(self.now_s()))

    def publish_state(self, s):
        if self._handles:
            self.state_pub.publish(conv.pressure_state(s.stamp, s.measured_kpa, s.setpoints_kpa,
                                                       s.vented, s.status))

    def publish_diagnostics(self):
        if self.driver is None:
            level, msg, d = conv.WARN, 'unconfigured', {}
        else:
            d = self.driver.diagnostics()
            if d['consecutive_failures'] >= 5:
                level, msg = conv.ERROR, f'link down: {d["consecutive_failures"]} writes failed {d["last_error"]}'
            elif d['consecutive_failures'] or d['transport_errors'] or d['no_answer']:
                level, msg = conv.WARN, 'link: some writes failed or got no answer'
            elif not d['active']:
                level, msg = conv.WARN, 'inactive (vented)'
            else:
                level, msg = conv.OK, d['status']
        self.diag_pub.publish(conv.diagnostic_array(self.now_s(), DIAG_NAME, 'valves', level, msg, d))

    def safe_stop(self):
        """Vent and close whatever the lifecycle state (Ctrl-C, external shutdown)."""
        if self.driver is not None and self.driver.opened:
            self.driver.close('process exit')


def main(args=None):
    argv = sys.argv if args is None else args
    parse_cli('ros2 run chordata_driver valves', __doc__, VALVE_PARAMS, remove_ros_args(argv)[1:])
    rclpy.init(args=args)
    node = None
    try:
        node = ValvesNode()
        if node.get_parameter('autostart').value:
            node.trigger_configure()
            if node.driver is None:
                return 1
            node.trigger_activate()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.safe_stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
