"""The real arm for the calibrate and check tools: commands on /chordata/pressure_cmd, tips from the
tracker; the node both tools are (ArmToolNode); and the same recording read from a rosbag2 bag
(rosbags, no rclpy for that part)."""
import time
from pathlib import Path

import numpy as np
from rclpy.node import Node

from chordata_driver.arm_protocol import Recording, run_plan
from dkmpc_common import topics
from dkmpc_ros.params import declare_settings


class RosArm:
    """A node's view of the arm.  Tips are kept with their header stamps (measurement time), commands
    with the node's clock when sent (the same host clock).  A tip in another frame than frame_id is
    refused and counted (e.g. calibrating on tips already in chordata_base)."""

    def __init__(self, node, n_channels, command_topic, tip_topic, frame_id):
        from geometry_msgs.msg import PointStamped

        from dkmpc_msgs.msg import PressureCommand
        from dkmpc_ros import qos
        self.node, self.n_channels, self.frame_id = node, int(n_channels), frame_id
        self.recording = Recording()
        self.wrong_frame = 0
        self.last_wrong_frame = ''
        self.pub = node.create_publisher(PressureCommand, command_topic, qos.STREAM_OUT)
        node.create_subscription(PointStamped, tip_topic, self._on_tip, qos.STREAM_IN)

    def now(self):
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _on_tip(self, msg):
        from dkmpc_common import conversions as cv
        if msg.header.frame_id != self.frame_id:
            self.wrong_frame += 1
            self.last_wrong_frame = msg.header.frame_id
            return
        self.recording.tips.append((cv.stamp_s(msg), cv.point_to_array(msg.point)))

    def command(self, p):
        from dkmpc_common import conversions as cv
        p = np.asarray(p, dtype=float)
        t = self.now()
        self.recording.commands.append((t, p.copy()))
        self.pub.publish(cv.pressure_command(p.tolist(), cv.to_ns(t)))

    def wait(self, duration_s):
        import rclpy
        deadline = time.monotonic() + duration_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return
            rclpy.spin_once(self.node, timeout_sec=min(left, 0.01))

    def wait_ready(self, timeout_s):
        """Until the valve driver subscribes and tips come in (in frame_id); a reason or ''."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.pub.get_subscription_count() > 0 and len(self.recording.tips) >= 5:
                return ''
            self.wait(0.05)
        if self.pub.get_subscription_count() == 0:
            return 'nothing subscribes to the pressure commands (is the valves node active?)'
        if self.wrong_frame:
            return (f'tips come in frame {self.last_wrong_frame!r}, expected {self.frame_id!r} '
                    '(see the README: the tracker runs with frame_id for this step)')
        return 'no tips from the tracker'

    def vent(self, repeats=5):
        for _ in range(repeats):
            self.command(np.zeros(self.n_channels))
            self.wait(0.02)

    def vent_at_exit(self):
        """vent() as a tool ends; with the context already gone (Ctrl-C) the valves' watchdog vents."""
        try:
            self.vent()
        except Exception:          # noqa: BLE001
            pass


class ArmToolNode(Node):
    """The node of a bring-up tool (calibrate, check): its settings (an ArmToolSettings) declared as
    parameters, the arm once connect()ed, a plan run on it when it is ready, and a vent whatever the end."""

    def __init__(self, name, settings_cls):
        super().__init__(name)
        self.s = declare_settings(self, settings_cls)
        self.arm = None

    def connect(self, frame_id):
        """The arm on the settings' topics, taking tips in frame_id."""
        self.arm = RosArm(self, self.s.n_channels, self.s.command_topic, self.s.tip_topic, frame_id)

    def run_when_ready(self, steps, what, **plan_args):
        """The recording of steps run on the arm (run_plan; plan_args: its max_kpa ...) once the valves
        subscribe and tips come in (wait_s), vented after; None, logged, when they do not."""
        why = self.arm.wait_ready(self.s.wait_s)
        if why:
            self.get_logger().error(f'not starting: {why}')
            return None
        self.get_logger().info(what)
        rec = run_plan(self.arm, steps, **plan_args)
        self.arm.vent()
        return rec

    def on_exit(self):
        if self.arm is not None:
            self.arm.vent_at_exit()


def read_bag(path, tip_topic=topics.resolved(topics.TIP), command_topic=topics.resolved(topics.PRESSURE_CMD),
             frame_id=None):
    """A recording from a rosbag2 bag (the message definitions are those stored in it): commands by
    their header stamps, tips by theirs; tips in another frame than frame_id (if given) skipped."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    path = Path(path)
    if not path.exists():
        raise ValueError(f'bag {path} does not exist')
    rec = Recording()
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in (tip_topic, command_topic)]
        topics = {c.topic for c in conns}
        missing = {tip_topic, command_topic} - topics
        if missing:
            raise ValueError(f'bag {path} has no {sorted(missing)} (topics: {sorted(c.topic for c in reader.connections)})')
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            st = msg.header.stamp
            t = st.sec + st.nanosec * 1e-9
            if conn.topic == command_topic:
                rec.commands.append((t, np.asarray(msg.pressures_kpa, dtype=float)))
            elif frame_id is None or msg.header.frame_id == frame_id:
                rec.tips.append((t, np.array([msg.point.x, msg.point.y, msg.point.z])))
    return rec
