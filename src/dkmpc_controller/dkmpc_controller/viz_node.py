"""ROS glue for the live view: `ros2 run dkmpc_controller viz`, a Foxglove WebSocket server.

Subscribes the tip, the reference path, the backbone markers, the commanded and measured
pressures and the controller status, and serves them to the Foxglove app (Open connection ->
Foxglove WebSocket -> ws://127.0.0.1:8765; the layout in config/foxglove_layout.json):
- 3D (SceneUpdate): /viz/tip (tip and its trail), /viz/reference (the path and where it is now),
  /viz/backbone; /viz/tf turns chordata_base (z down) under a z-up 'world';
- plots (JSON, the ROS field names): the pressure command, state and controller status on their
  ROS topic names, and /viz/tracking (tip, reference and error in mm).
The scene and rows are built by viz_scene (no rclpy).  Parameters: VizSettings (settings.py).
"""
import json
import sys
from collections import deque

import foxglove
from foxglove.channels import FrameTransformChannel, SceneUpdateChannel
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import Marker, MarkerArray

from dkmpc_common import conversions as cv
from dkmpc_msgs.msg import ControllerStatus, PressureCommand, PressureState
from dkmpc_ros import qos
from dkmpc_ros.node_main import run_node
from dkmpc_ros.params import declare_settings

from . import viz_scene as vs
from .settings import VizSettings

# the sim publishes its markers reliable with depth 1; best effort matches any publisher
MARKERS_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
STATUS_FIELDS = tuple(vs.SCHEMAS['status']['properties'])


def json_channel(topic, kind):
    """A JSON channel whose schema has a readable name in the app (dkmpc.pressure_state, ...)."""
    schema = foxglove.Schema(name=f'dkmpc.{kind}', encoding='jsonschema',
                             data=json.dumps(vs.SCHEMAS[kind]).encode())
    return foxglove.Channel(topic, schema=schema, message_encoding='json')


class VizNode(Node):
    def __init__(self):
        super().__init__('viz')
        s = self.s = declare_settings(self, VizSettings)
        self.server = foxglove.start_server(name='dkmpc', host=s.host, port=s.port)
        self.ch_tip = SceneUpdateChannel('/viz/tip')
        self.ch_ref = SceneUpdateChannel('/viz/reference')
        self.ch_backbone = SceneUpdateChannel('/viz/backbone')
        self.ch_tf = FrameTransformChannel('/viz/tf')
        self.ch_tracking = json_channel('/viz/tracking', 'tracking')
        # the Foxglove channels carry the ROS topics' resolved names (the layout plots /chordata/...)
        name = lambda t: self.resolve_topic_name(t)
        self.ch_cmd = json_channel(name(s.command_topic), 'pressure_cmd')
        self.ch_state = json_channel(name(s.pressure_state_topic), 'pressure_state')
        self.ch_status = json_channel(name(s.status_topic), 'status')
        self.trail = deque(maxlen=max(s.trail_length, 1))
        self.frame = s.frame_id
        self.path = None                          # (times s, xyz m) of the newest reference
        self.tip_ns = None                        # stamp of the newest tip: the time of a replayed bag too
        self.create_subscription(PointStamped, s.tip_topic, self.on_tip, qos.STREAM_IN)
        self.create_subscription(Path, s.reference_topic, self.on_path, qos.LATCHED)
        self.create_subscription(MarkerArray, s.marker_topic, self.on_markers, MARKERS_QOS)
        self.create_subscription(PressureCommand, s.command_topic, self.on_command, qos.STREAM_IN)
        self.create_subscription(PressureState, s.pressure_state_topic, self.on_state, qos.STREAM_IN)
        self.create_subscription(ControllerStatus, s.status_topic, self.on_status, qos.STATUS)
        # the SDK keeps no last message: what changes rarely is sent again for apps that connect later
        self.create_timer(1.0, self.republish)
        self.republish()
        self.get_logger().info(f'Foxglove WebSocket server on ws://{s.host}:{self.server.port} '
                               '(Foxglove app: Open connection -> Foxglove WebSocket)')

    def now_ns(self):
        return self.get_clock().now().nanoseconds

    def on_tip(self, msg):
        xyz = cv.point_to_array(msg.point)
        self.frame = msg.header.frame_id or self.frame
        self.trail.append(xyz)
        t_ns = self.tip_ns = cv.stamp_ns(msg)
        self.ch_tip.log(vs.tip_scene(list(self.trail), t_ns, self.frame))
        ref = vs.reference_at(t_ns * 1e-9, *self.path) if self.path else None
        self.ch_tracking.log(vs.tracking_row(xyz, ref))

    def on_path(self, msg):
        t, xyz = cv.path_to_arrays(msg)
        self.path = (t, xyz) if len(t) else None
        self.publish_reference()

    def publish_reference(self):
        if self.path is None:
            return
        now = self.tip_ns if self.tip_ns is not None else self.now_ns()
        self.ch_ref.log(vs.reference_scene(self.path[1], vs.reference_at(now * 1e-9, *self.path), now, self.frame))

    def on_markers(self, msg):
        strips, spheres = [], []
        for m in msg.markers:
            if m.type in (Marker.LINE_STRIP, Marker.LINE_LIST, Marker.POINTS, Marker.SPHERE_LIST):
                (strips if m.type != Marker.SPHERE_LIST else spheres).append(cv.points_to_array(m.points))
            elif m.type == Marker.SPHERE:
                spheres.append(cv.point_to_array(m.pose.position)[None])
        spheres = [p for group in spheres for p in group]
        frame = msg.markers[0].header.frame_id if msg.markers else self.frame
        self.ch_backbone.log(vs.backbone_scene(strips, spheres, self.now_ns(), frame or self.frame))

    def on_command(self, msg):
        self.ch_cmd.log({'pressures_kpa': list(msg.pressures_kpa)})

    def on_state(self, msg):
        self.ch_state.log({'pressures_kpa': list(msg.pressures_kpa), 'setpoints_kpa': list(msg.setpoints_kpa),
                           'vented': bool(msg.vented), 'status': msg.status})

    def on_status(self, msg):
        self.ch_status.log({f: getattr(msg, f) for f in STATUS_FIELDS})

    def republish(self):
        self.ch_tf.log(vs.world_transform(self.now_ns(), self.frame))
        self.publish_reference()

    def on_exit(self):
        self.server.stop()


# what --help says, for users (the module docstring above is for developers)
HELP = """The live view: a Foxglove WebSocket server (ws://127.0.0.1:8765 by default) showing the tip with
its trail, the reference path, the backbone, the commanded and measured pressures and the
controller's status.  In the Foxglove app: Open connection -> Foxglove WebSocket -> the address,
then import the layout src/dkmpc_controller/config/foxglove_layout.json.
"""


def main(args=None):
    return run_node('ros2 run dkmpc_controller viz', VizNode, [VizSettings], HELP, args)


if __name__ == '__main__':
    sys.exit(main())
