"""Every topic and service name of the workspace, in one place (no rclpy).

Names are relative: a node resolves them in its namespace, so `--ros-args -r __ns:=/arm2` moves a
whole graph (sim, encoder, reference, mpc, drivers, recorder) to /arm2/chordata/tip, ...  In the
root namespace (no remapping) they resolve to the absolute names the workspace always had:
'chordata/tip' is /chordata/tip.  Nodes take them as the defaults of their *_topic parameters; a
user's absolute name (-p tip_topic:=/other/tip) stays absolute.

Two names stay absolute on purpose:
- CLOCK, /clock: use_sim_time subscribes to /clock whatever the namespace (rclpy's TimeSource), so
  the simulator and `play --clock` must publish it there; one clock per domain.
- DIAGNOSTICS, /diagnostics: one aggregator per domain reads it (diagnostic_updater's convention);
  each status names its node (ros2 run ... -r __node:= for a second arm's drivers).
The lifecycle and parameter services are the nodes' own (/<ns>/<node>/...), so they move with them.
"""

# the arm: the tracker or the simulator, the valves or the simulator
TIP = 'chordata/tip'                         # geometry_msgs/PointStamped, m in chordata_base
TIP_POSE = 'chordata/tip_pose'               # geometry_msgs/PoseStamped (tracker, publish_pose)
PRESSURE_CMD = 'chordata/pressure_cmd'       # dkmpc_msgs/PressureCommand
PRESSURE_STATE = 'chordata/pressure_state'   # dkmpc_msgs/PressureState
BACKBONE = 'chordata/backbone'               # visualization_msgs/MarkerArray (sim, publish_markers)

# the controller's side
REFERENCE = 'dkmpc/reference'                # nav_msgs/Path, latched
STATUS = 'dkmpc/status'                      # dkmpc_msgs/ControllerStatus
MODEL_INFO = 'dkmpc/model_info'              # std_msgs/String JSON, latched
ENCODE = 'dkmpc/encode'                      # service dkmpc_msgs/srv/Encode
DECODE = 'dkmpc/decode'                      # service dkmpc_msgs/srv/Decode

# global on purpose (see above)
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'

# what `record` records when given no topics, and the topics of a training bag
RECORDED = (TIP, PRESSURE_CMD, PRESSURE_STATE)


def resolved(name: str, namespace: str = '/') -> str:
    """The absolute name a relative ``name`` has in ``namespace`` (how a bag recorded there names it):
    resolved('chordata/tip') == '/chordata/tip', resolved('chordata/tip', '/arm2') == '/arm2/chordata/tip'."""
    if name.startswith('/'):
        return name
    return namespace.rstrip('/') + '/' + name
