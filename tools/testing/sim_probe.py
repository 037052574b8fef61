"""A test client of the `sim` node: its tip, pressure state and diagnostics, and a command publisher."""
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

import dkmpc_testing
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_msgs.msg import PressureCommand, PressureState

NAME = 'chordata_sim: simulator'


class Probe:
    def __init__(self, node):
        self.node = node
        self.tips, self.states, self.diags = [], [], []
        node.create_subscription(PointStamped, topics.TIP, self.tips.append, qos_profile_sensor_data)
        node.create_subscription(PressureState, topics.PRESSURE_STATE, self.states.append,
                                 qos_profile_sensor_data)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.diags.append, 10)
        self.cmd = node.create_publisher(PressureCommand, topics.PRESSURE_CMD,
                                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def spin_until(self, pred, timeout):
        return dkmpc_testing.spin_until(self.node, pred, timeout)

    def send(self, values):
        self.cmd.publish(cv.pressure_command(values, 0))

    def diag(self):
        return cv.diagnostic_values(self.diags[-1], NAME) if self.diags else {}

    def wait_ready(self, proc):
        assert self.spin_until(lambda: len(self.tips) >= 5 and self.cmd.get_subscription_count() > 0, 30.0), \
            f'no tip from the sim node:\n{proc.output()}'
