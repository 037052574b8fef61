"""ROS glue for the valve driver: `ros2 run chordata_driver valves --ros-args --params-file valves.yaml`.

A lifecycle node: configure opens the transport (and vents), activate enables output, deactivate,
error and shutdown vent every channel to 0 kPa.  autostart:=true configures and activates at
start.  While active, every 1/rate_hz it writes the safety core's setpoints (validated, clamped,
rate-limited, watchdog) to the device and publishes /chordata/pressure_state; /diagnostics
counts rejections, clamps, watchdog trips and link errors (WARN for a period that had any).
"""
import sys

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import TransitionCallbackReturn

from chordata_driver.settings import ValveSettings, build_valves, valve_limits
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_msgs.msg import PressureCommand, PressureState
from dkmpc_ros import qos
from dkmpc_ros.node_main import run_node
from dkmpc_ros.params import declare_settings

DIAG_NAME = 'chordata_driver: valves'


class ValvesNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__('valves', **kwargs)
        self.s = declare_settings(self, ValveSettings)
        valve_limits(self.s)                 # limits refused at start, not only at configure
        self.driver = None
        self.configure_error = ''
        self._handles = []
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.create_timer(self.s.diagnostics_period_s, self.publish_diagnostics)

    def now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def autostart(self):
        """configure + activate (autostart:=true); RuntimeError if the device does not open."""
        self.trigger_configure()
        if self.driver is None:
            raise RuntimeError(f'configure failed: {self.configure_error}')
        self.trigger_activate()

    # -- lifecycle -----------------------------------------------------------------------------
    def on_configure(self, state):
        s = self.s
        try:
            driver = build_valves(s)
            driver.open()
        except Exception as e:          # noqa: BLE001 - any failure of the device: said, the node stays up
            self.configure_error = str(e)
            self.get_logger().error(f'configure failed: {e}')
            return TransitionCallbackReturn.FAILURE
        self.driver = driver
        self._handles = [
            self.create_subscription(PressureCommand, s.command_topic, self.on_command, qos.STREAM_IN),
            # a state each tick and, with write_on_command, one per command (commands come slower than ticks)
            self.create_publisher(PressureState, s.state_topic,
                                  qos.stream_out(s.rate_hz * (2 if s.write_on_command else 1))),
            self.create_timer(1.0 / s.rate_hz, self.on_tick),
        ]
        self.state_pub = self._handles[1]
        self.get_logger().info(f'configured: backend {s.backend}, {driver.core.n_channels} channels, '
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
        if self._accept(msg) and self.s.write_on_command:
            self.on_tick()

    def _accept(self, msg):
        verdict = self.driver.command(cv.command_to_array(msg), self.now_s())
        if not verdict.accepted:
            self.get_logger().warn(verdict.reason, throttle_duration_sec=2.0)
        return verdict.accepted

    def _take_waiting_commands(self):
        """rclpy's executor runs a ready timer before a ready subscription: after this process stalled
        past the watchdog timeout (a loaded host), the tick would vent although a fresh command already
        waits in the queue. The tick takes those first; a stalled controller or link still vents."""
        sub = self._handles[0]
        with sub.handle:
            while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
                self._accept(taken[0])

    def on_tick(self):
        self._take_waiting_commands()
        trips = self.driver.core.counters['watchdog_trips']
        state = self.driver.tick(self.now_s())
        if self.driver.core.counters['watchdog_trips'] > trips:    # on the console, not only in /diagnostics
            self.get_logger().warn(f'{state.status} (watchdog_timeout_s {self.s.watchdog_timeout_s:g} s): '
                                   'every channel at 0 kPa until a new valid command')
        self.publish_state(state)

    def publish_state(self, s):
        if self._handles:
            self.state_pub.publish(cv.pressure_state(s.measured_kpa, s.setpoints_kpa, cv.to_ns(s.stamp),
                                                     s.vented, s.status))

    def publish_diagnostics(self):
        if self.driver is None:
            level, msg, d = cv.WARN, 'unconfigured', {}
        else:
            level, msg, d = self.driver.report()
        self.diag_pub.publish(cv.diagnostic_array(DIAG_NAME, 'valves', level, msg, d, self.get_clock().now().nanoseconds))

    def on_exit(self):
        """Vent and close whatever the lifecycle state (Ctrl-C, external shutdown, a failed start)."""
        if self.driver is not None and self.driver.opened:
            self.driver.close('process exit')


def make_node():
    node = ValvesNode()
    if node.s.autostart:
        try:
            node.autostart()
        except Exception:
            node.on_exit()
            node.destroy_node()
            raise
    return node


# what --help says, for users (the module docstring above is for developers)
HELP = """The valve driver of the real arm: it writes the pressure commands it receives on
chordata/pressure_cmd to the valve controller (backend serial, modbus, or null for a dry run) and
publishes the measured pressures on chordata/pressure_state.  It starts vented; each channel is
clamped to limits.min_kpa..limits.max_kpa and ramps at max_rate_kpa_s; every channel vents when no
valid command came for watchdog_timeout_s (a WARN line says so).  A lifecycle node: without
-p autostart:=true it waits to be configured and activated.  Hardware values (serial.port, ...)
have no defaults; start from config/valves.yaml.
"""


def main(args=None):
    return run_node('ros2 run chordata_driver valves', make_node, [ValveSettings], HELP, args)


if __name__ == '__main__':
    sys.exit(main())
