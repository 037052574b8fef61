"""The settings of the controller's nodes: one dataclass each, the source of their parameters (no rclpy).

MPCNodeSettings is MPCConfig (the controller core's settings, same names) plus what only the node
uses; config/mpc.yaml holds its defaults and config/kmpc.yaml an overlay for RBF models, both
checked against it in the tests.  ReferenceSettings are the reference node's.
"""
from dataclasses import dataclass, fields

from dkmpc_common import topics
from dkmpc_common.arm_geometry import PLAUSIBLE_MAX_M, PLAUSIBLE_MIN_M
from dkmpc_common.settings import param, section

from .mpc import MPCConfig
from .trajectories import DEFAULTS

# why what guards a lost tracker stays read-only while the arm runs (the refusal says it)
SAFETY = 'it guards the arm when the tracker is lost: change it with a restart, deliberately'


@dataclass
class MPCNodeSettings(MPCConfig):
    # the node runs in real time: a late solve must not delay the command (in-process runs keep
    # MPCConfig's 0, no wall-clock cut-off, so that a seed gives one result)
    time_limit_s: float = param(0.02, 'a solve longer than this falls back to the shifted plan (0: none)',
                                lo=0.0, hi=10.0, unit='s')
    model: str = param(None, 'path of the model artifact (.npz) written by train', type='string', required=True,
                       fixed='the QP and the estimator are built from the model at start')
    control_rate_hz: float = param(20.0, 'control rate (default: the tracker rate)', lo=1.0, hi=200.0, unit='Hz',
                                   fixed="the model's time step and the timer are fixed at start")
    reference_lead_s: float = param(0.0, 'references sampled this far ahead of now', lo=-5.0, hi=5.0, unit='s',
                                    read_only=False)
    pose_timeout_s: float = param(0.5, 'no pose for longer than this: stop planning (hold or vent)',
                                  lo=0.01, hi=60.0, unit='s', fixed=SAFETY)
    on_pose_timeout: str = param('hold', 'what the command becomes without a fresh pose: hold (the last '
                                 'command, at most hold_timeout_s) | vent (0 kPa at once)', choices=('hold', 'vent'),
                                 fixed=SAFETY)
    hold_timeout_s: float = param(2.0, 'hold the last command at most this long without a pose, then vent',
                                  lo=0.0, hi=3600.0, unit='s', fixed=SAFETY)
    tip_topic: str = param(topics.TIP, 'geometry_msgs/PointStamped tip input (sensor QoS)')
    reference_topic: str = param(topics.REFERENCE, 'nav_msgs/Path reference input (latched)')
    command_topic: str = param(topics.PRESSURE_CMD, 'dkmpc_msgs/PressureCommand output')
    pressure_state_topic: str = param(topics.PRESSURE_STATE, 'dkmpc_msgs/PressureState of the valves or '
                                      'sim: its channel count must equal the model\'s inputs')
    status_topic: str = param(topics.STATUS, 'dkmpc_msgs/ControllerStatus output')
    model_info_topic: str = param(topics.MODEL_INFO, "the encoder's latched model identity (std_msgs/String JSON)")
    diagnostics_period_s: float = param(1.0, 'seconds between /diagnostics messages: the step time per stage, '
                                        'the tick jitter and the missed deadlines over the last 400 ticks '
                                        '(timing.py)', lo=0.05, hi=60.0, unit='s')
    encoder_check_timeout_s: float = param(3.0, 'how long to wait for the encoder model identity at start',
                                           lo=0.0, hi=60.0, unit='s')

    def mpc_config(self) -> MPCConfig:
        return MPCConfig(**{f.name: getattr(self, f.name) for f in fields(MPCConfig)})


# why the reference's box stays read-only while it runs (the refusal of a change says it)
BOX = 'the box guards against a path in the wrong unit: change it with a restart, deliberately'


@dataclass
class PlausibleBox:
    min_m: list = param(list(PLAUSIBLE_MIN_M), 'a path with a point below this corner (x, y, z in chordata_base) is '
                        'refused', length=3, unit='m', fixed=BOX)
    max_m: list = param(list(PLAUSIBLE_MAX_M), 'a path with a point above this corner is refused (a CSV in '
                        'millimetres read as metres)', length=3, unit='m', fixed=BOX)


LIVE = dict(read_only=False)      # the trajectory's settings: a change publishes the new path at once


@dataclass
class ReferenceSettings:
    # the names the tracker and excite use for the same ideas (issue 27); the old ones are refused naming these
    RENAMED = {'duration': 'duration_s', 'plausible_min_m': 'plausible.min_m', 'plausible_max_m': 'plausible.max_m'}
    trajectory: str = param('O', 'O | T | H | U (the letters) | targets | circle | figure8 | steps | the path of a '
                            'CSV file with columns t,x,y,z (s, m)', **LIVE)
    size: float = param(0.0, 'letter / square / curve size (0: the default for the trajectory)', lo=0.0, hi=1.0,
                        unit='m', **LIVE)
    centre: list = param([0.0], 'centre of the figure (x, y, z); [0.0]: the default for the trajectory', unit='m',
                         **LIVE)
    plane: str = param(DEFAULTS['plane'], 'plane of the figure', choices=('xy', 'xz', 'yz'), **LIVE)
    duration_s: float = param(DEFAULTS['duration'], 'letters: time for the whole stroke', lo=0.1, hi=3600.0,
                              unit='s', **LIVE)
    speed: float = param(0.0, 'letters, circle, figure8: speed along the path (0: use duration_s)', lo=0.0, hi=1.0,
                         unit='m/s', **LIVE)
    dwell: float = param(DEFAULTS['dwell'], 'targets, steps: time at each target', lo=0.1, hi=3600.0, unit='s',
                         **LIVE)
    dt: float = param(DEFAULTS['dt'], 'spacing of the path poses', lo=0.001, hi=10.0, unit='s', **LIVE)
    start_delay_s: float = param(2.0, 'the first pose is stamped this long after start (or after a change)',
                                 lo=0.0, hi=3600.0, unit='s', **LIVE)
    repeat: bool = param(False, 'publish the next lap when one ends', **LIVE)
    frame_id: str = param('chordata_base', 'frame of the path')
    topic: str = param(topics.REFERENCE, 'nav_msgs/Path output (latched)')
    plausible: PlausibleBox = section(PlausibleBox)
    model_info_topic: str = param(topics.MODEL_INFO, "the encoder's latched model info: a path leaving the "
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
    tip_topic: str = param(topics.TIP, 'geometry_msgs/PointStamped in (sensor QoS)')
    reference_topic: str = param(topics.REFERENCE, 'nav_msgs/Path in (latched)')
    marker_topic: str = param(topics.BACKBONE, 'visualization_msgs/MarkerArray of the backbone in '
                              '(the sim with publish_markers:=true)')
    command_topic: str = param(topics.PRESSURE_CMD, 'dkmpc_msgs/PressureCommand in: commanded pressures')
    pressure_state_topic: str = param(topics.PRESSURE_STATE, 'dkmpc_msgs/PressureState in: measured pressures')
    status_topic: str = param(topics.STATUS, 'dkmpc_msgs/ControllerStatus in')
