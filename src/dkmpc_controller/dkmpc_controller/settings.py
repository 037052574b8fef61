"""The settings of the controller's nodes: one dataclass each, the source of their parameters (no rclpy).

MpcNodeSettings is MPCConfig (the controller core's settings, same names) plus what only the node
uses; config/mpc.yaml holds its defaults and config/kmpc.yaml an overlay for RBF models, both
checked against it in the tests.  ReferenceSettings are the reference node's.
"""
from dataclasses import dataclass, fields

from dkmpc_ros.settings import param

from .mpc import MPCConfig
from .references import DEFAULTS, PLAUSIBLE_MAX_M, PLAUSIBLE_MIN_M


@dataclass
class MpcNodeSettings(MPCConfig):
    # the node runs in real time: a late solve must not delay the command (in-process runs keep
    # MPCConfig's 0, no wall-clock cut-off, so that a seed gives one result)
    time_limit_s: float = param(0.02, 'a solve longer than this falls back to the shifted plan (0: none)',
                                lo=0.0, hi=10.0, unit='s')
    model: str = param(None, 'path of the model artifact (.npz) written by train', type='string', required=True)
    control_rate_hz: float = param(20.0, 'control rate (default: the tracker rate)', lo=1.0, hi=200.0, unit='Hz')
    reference_lead_s: float = param(0.0, 'references sampled this far ahead of now', lo=-5.0, hi=5.0, unit='s')
    pose_timeout_s: float = param(0.5, 'no pose for longer than this: stop planning (hold or vent)',
                                  lo=0.01, hi=60.0, unit='s')
    on_pose_timeout: str = param('hold', 'what the command becomes without a fresh pose: hold (the last '
                                 'command, at most hold_timeout_s) | vent (0 kPa at once)', choices=('hold', 'vent'))
    hold_timeout_s: float = param(2.0, 'hold the last command at most this long without a pose, then vent',
                                  lo=0.0, hi=3600.0, unit='s')
    tip_topic: str = param('/chordata/tip', 'geometry_msgs/PointStamped tip input (sensor QoS)')
    reference_topic: str = param('/dkmpc/reference', 'nav_msgs/Path reference input (latched)')
    command_topic: str = param('/chordata/pressure_cmd', 'dkmpc_msgs/PressureCommand output')
    pressure_state_topic: str = param('/chordata/pressure_state', 'dkmpc_msgs/PressureState of the valves or '
                                      'sim: its channel count must equal the model\'s inputs')
    status_topic: str = param('/dkmpc/status', 'dkmpc_msgs/ControllerStatus output')
    model_info_topic: str = param('/dkmpc/model_info', "the encoder's latched model identity (std_msgs/String JSON)")
    diagnostics_period_s: float = param(1.0, 'seconds between /diagnostics messages: the step time per stage, '
                                        'the tick jitter and the missed deadlines over the last 400 ticks '
                                        '(timing.py)', lo=0.05, hi=60.0, unit='s')
    encoder_check_timeout_s: float = param(3.0, 'how long to wait for the encoder model identity at start',
                                           lo=0.0, hi=60.0, unit='s')

    def mpc_config(self) -> MPCConfig:
        return MPCConfig(**{f.name: getattr(self, f.name) for f in fields(MPCConfig)})


@dataclass
class ReferenceSettings:
    trajectory: str = param('O', 'O | T | H | U | targets | path of a CSV with columns t,x,y,z')
    size: float = param(0.0, 'letter / square size (0: the default for the trajectory)', lo=0.0, hi=1.0, unit='m')
    centre: list = param([0.0], 'centre of the figure (x, y, z); [0.0]: the default for the trajectory', unit='m')
    plane: str = param(DEFAULTS['plane'], 'plane of the figure', choices=('xy', 'xz', 'yz'))
    duration: float = param(DEFAULTS['duration'], 'letters: time for the whole stroke', lo=0.1, hi=3600.0, unit='s')
    speed: float = param(0.0, 'letters: speed along the stroke (0: use duration)', lo=0.0, hi=1.0, unit='m/s')
    dwell: float = param(DEFAULTS['dwell'], 'targets: time at each target', lo=0.1, hi=3600.0, unit='s')
    dt: float = param(DEFAULTS['dt'], 'spacing of the path poses', lo=0.001, hi=10.0, unit='s')
    start_delay_s: float = param(2.0, 'the first pose is stamped this long after start', lo=0.0, hi=3600.0, unit='s')
    repeat: bool = param(False, 'publish the next lap when one ends')
    frame_id: str = param('chordata_base', 'frame of the path')
    topic: str = param('/dkmpc/reference', 'nav_msgs/Path output (latched)')
    plausible_min_m: list = param(list(PLAUSIBLE_MIN_M), 'a path with a point below this corner (x, y, z in '
                                  'chordata_base) is refused', length=3, unit='m')
    plausible_max_m: list = param(list(PLAUSIBLE_MAX_M), 'a path with a point above this corner is refused '
                                  '(a CSV in millimetres read as metres)', length=3, unit='m')
    model_info_topic: str = param('/dkmpc/model_info', "the encoder's latched model info: a path leaving the "
                                  'training range of the tip (tip_range_m) is warned about')


@dataclass
class VizSettings:
    host: str = param('127.0.0.1', 'address the Foxglove WebSocket server binds to (127.0.0.1: this machine only; '
                      '0.0.0.0: every interface, for the app on another computer)')
    port: int = param(8765, 'port of the Foxglove WebSocket server (0: any free one, logged at start)',
                      lo=0, hi=65535)
    frame_id: str = param('chordata_base', 'frame of the scene when a message has none')
    trail_length: int = param(200, 'tip positions kept in the trail drawn behind the tip (20 Hz: 10 s)',
                              lo=0, hi=100000)
    tip_topic: str = param('/chordata/tip', 'geometry_msgs/PointStamped in (sensor QoS)')
    reference_topic: str = param('/dkmpc/reference', 'nav_msgs/Path in (latched)')
    marker_topic: str = param('/chordata/backbone', 'visualization_msgs/MarkerArray of the backbone in '
                              '(the sim with publish_markers:=true)')
    command_topic: str = param('/chordata/pressure_cmd', 'dkmpc_msgs/PressureCommand in: commanded pressures')
    pressure_state_topic: str = param('/chordata/pressure_state', 'dkmpc_msgs/PressureState in: measured pressures')
    status_topic: str = param('/dkmpc/status', 'dkmpc_msgs/ControllerStatus in')
