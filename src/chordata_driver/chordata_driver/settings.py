"""The two nodes' settings, one dataclass each, and the objects built from them (no rclpy).

Hardware-specific values (ports, library paths, calibration) have no defaults: they must come from a
parameter file or the command line, and are required for the backends that use them.
``build_tracker`` / ``build_valves`` turn settings into the plain-Python driver objects and raise
ValueError naming what is wrong.
"""
from dataclasses import dataclass

import numpy as np

from chordata_driver.rigid_transform import RigidTransform
from chordata_driver.tracker_clock import ClockMapper
from chordata_driver.tracker_core import TrackerBackend, TrackerCore
from chordata_driver.valve_core import ValveLimits, ValveSafetyCore
from chordata_driver.valve_driver import ValveDriver
from chordata_driver.valve_modbus import ModbusTransport
from chordata_driver.valve_transports import NullTransport, SerialTransport, ValveTransport
from dkmpc_common import topics
from dkmpc_common.arm_geometry import PLAUSIBLE_MAX_M, PLAUSIBLE_MIN_M, PlausibleVolume
from dkmpc_common.settings import param, section

CAMERAS = ('mtc', 'udp')


@dataclass
class ArmToolSettings:
    """What the bring-up tools (calibrate, check) share: how they reach the valves and the arm."""
    bellows_phase_deg: list = param([0.0, 0.0, 0.0], 'angle of bellows 0 of each segment about the base z', length=3,
                                    unit='deg')
    n_channels: int = param(9, 'channels of the valve driver', lo=1, hi=32)
    command_topic: str = param(topics.PRESSURE_CMD, 'PressureCommand output')
    tip_topic: str = param(topics.TIP, 'geometry_msgs/PointStamped tip input from the tracker, in the tool\'s frame '
                           '(calibrate: camera_frame_id, check: frame_id)')
    wait_s: float = param(20.0, 'wait this long for the valves node and the first tips', lo=0.5, hi=600.0, unit='s')


@dataclass
class Calibration:
    translation_m: list = param(None, 'camera origin in chordata_base [x, y, z] (p_base = R p_camera + t)',
                                type='double_array', length=3, unit='m', required=CAMERAS)
    rotation_xyzw: list = param(None, 'camera orientation in chordata_base, quaternion [x, y, z, w]',
                                type='double_array', length=4, required=CAMERAS)


@dataclass
class TrackerClock:
    mode: str = param('auto', 'frame time -> ROS time: auto (mtc: arrival, the device clock drifts; udp: device) | '
                      'device (epoch + t; udp: t is Unix time) | estimate (offset from the fastest frames) | '
                      'arrival (host time of arrival - latency_s)', choices=('auto',) + ClockMapper.MODES)
    latency_s: float = param(0.0, 'estimate/arrival modes: known minimum delivery latency', lo=0.0, hi=1.0, unit='s')
    warn_moved_ms: float = param(20.0, 'mode device: diagnostics warn when the device clock moved this far against '
                                 'the host since the start', lo=0.0, hi=10000.0, unit='ms')


@dataclass
class Plausible:
    # the box of dkmpc_common.arm_geometry (a tip outside it is a unit or calibration mistake, never the arm);
    # changeable while the tracker runs (ros2 param set /tracker plausible.max_m ...): the next frame is judged by it
    min_m: list = param(list(PLAUSIBLE_MIN_M), 'lowest plausible tip in chordata_base [x, y, z]; a tip outside '
                        'min_m..max_m is not published (diagnostics warn)', length=3, unit='m', read_only=False)
    max_m: list = param(list(PLAUSIBLE_MAX_M), 'highest plausible tip in chordata_base [x, y, z]', length=3, unit='m',
                        read_only=False)


@dataclass
class Mtc:
    library: str = param(None, 'path of libMTC.so', type='string', required=('mtc',))
    calibration_dir: str = param(None, 'MicronTracker calibration files folder (CalibrationFiles)',
                                 type='string', required=('mtc',))
    marker_dir: str = param(None, 'marker templates folder (Markers)', type='string', required=('mtc',))
    marker_name: str = param(None, 'name of the tip marker template', type='string', required=('mtc',))
    streaming_mode: list = param([], 'Cameras_StreamingModeSet values [frame type, decimation, bit depth] from '
                                 'your MTC.h (bindings disagree: Dec41 is 3 or 4); [] (default) keeps the camera\'s '
                                 'mode; the mode it runs is read back and reported', type='integer_array')
    handle_bits: int = param(64, 'width of mtHandle in your libMTC.so: 64 (MTC 4, _LINUX64) or 32', lo=32, hi=64)
    template_index_base: str = param('auto', 'first index of Markers_TemplateItemGet: auto (try 0..count, skip the '
                                     'refused end) | 1 (IGSTK, the SDK users) | 0', choices=('auto', '0', '1'))
    rotation: str = param('conjugate', 'Xform3D_RotQuaternionsGet is the conjugate of marker->camera (IGSTK, '
                          'Air-Surgical, cisst): conjugate (default) | as_read', choices=('conjugate', 'as_read'))


@dataclass
class Udp:
    host: str = param('127.0.0.1', 'address to bind (0.0.0.0: every interface)')
    port: int = param(5005, 'UDP port to bind (0: a free one, logged at start)', lo=0, hi=65535)
    allowed_sources: list = param(['127.0.0.1'], 'source addresses (or networks, e.g. 192.168.1.0/24) whose '
                                  'datagrams are accepted; others are dropped and counted', type='string_array')


@dataclass
class TrackerSettings:
    backend: str = param(None, 'tracker device: mtc (MicronTracker, libMTC.so) | udp (frames over UDP)',
                         type='string', choices=CAMERAS, required=True)
    autostart: bool = param(True, 'configure and activate at start (false: wait for the lifecycle services)')
    tip_topic: str = param(topics.TIP, 'PointStamped output, metres in frame_id')
    pose_topic: str = param(topics.TIP_POSE, 'PoseStamped output (when publish_pose)')
    publish_pose: bool = param(False, 'also publish the marker pose as PoseStamped')
    frame_id: str = param('chordata_base', 'frame of the published tip')
    calibration: Calibration = section(Calibration)
    tip_offset_m: list = param([0.0, 0.0, 0.0], 'tip point in the marker frame (needs orientation)',
                               length=3, unit='m')
    clock: TrackerClock = section(TrackerClock)
    plausible: Plausible = section(Plausible)
    read_timeout_s: float = param(0.5, 'wait at most this long for a frame before checking for shutdown',
                                  lo=0.01, hi=10.0, unit='s')
    stale_after_s: float = param(1.0, 'diagnostics warn and report 0 Hz when no frame arrived for this long',
                                 lo=0.01, hi=60.0, unit='s')
    diagnostics_period_s: float = param(1.0, 'period of /diagnostics', lo=0.05, hi=60.0, unit='s')
    mtc: Mtc = section(Mtc)
    udp: Udp = section(Udp)


@dataclass
class ValveLimitSettings:
    min_kpa: list = param([0.0], 'lower limit per channel (one value: every channel)', lo=0.0, hi=1000.0, unit='kPa')
    max_kpa: list = param([40.0], 'upper limit per channel (one value: every channel); at most rated_max_kpa',
                          lo=0.0, hi=1000.0, unit='kPa')


@dataclass
class SerialSettings:
    port: str = param(None, 'serial device of the valve microcontroller, e.g. /dev/ttyACM0', type='string',
                      required=('serial',))
    baudrate: int = param(115200, 'baud rate', lo=1200, hi=10_000_000)
    ack_timeout_s: float = param(0.02, 'wait this long for an ACK before resending', lo=0.001, hi=5.0, unit='s')
    retries: int = param(2, 'resends of a frame before it counts as lost', lo=0, hi=20)


@dataclass
class ModbusSettings:
    mode: str = param('tcp', 'tcp | rtu', choices=('tcp', 'rtu'))
    host: str = param('', 'controller address (mode tcp; required there)')
    port: int = param(502, 'TCP port (mode tcp)', lo=1, hi=65535)
    serial_port: str = param('', 'serial device (mode rtu; required there)')
    baudrate: int = param(19200, 'baud rate (mode rtu)', lo=1200, hi=10_000_000)
    device_id: int = param(1, 'Modbus unit / device id', lo=0, hi=247)
    setpoint_address: int = param(0, 'first holding register of the setpoints (one per channel)', lo=0, hi=65535)
    measured_address: int = param(0, 'first register of the measured pressures', lo=0, hi=65535)
    measured_kind: str = param('input', 'measured pressures in input | holding registers, or none',
                               choices=('input', 'holding', 'none'))
    scale: float = param(100.0, 'register counts per kPa (100: 0.01 kPa per count)', lo=1e-6, hi=1e6)
    timeout_s: float = param(0.5, 'Modbus request timeout', lo=0.001, hi=10.0, unit='s')


@dataclass
class ValveSettings:
    backend: str = param(None, 'valve device: serial (microcontroller) | modbus (TCP/RTU controller) | null (dry run)',
                         type='string', choices=('serial', 'modbus', 'null'), required=True)
    autostart: bool = param(False, 'configure and activate at start (for ros2 run by hand)')
    n_channels: int = param(9, 'number of pressure channels', lo=1, hi=32)
    rated_max_kpa: float = param(40.0, 'rated pressure of the valves and bellows: limits above it are refused '
                                 '(raise it only for hardware rated higher)', lo=0.0, hi=1000.0, unit='kPa')
    limits: ValveLimitSettings = section(ValveLimitSettings)
    max_rate_kpa_s: float = param(200.0, 'largest setpoint change per second', lo=0.1, hi=100000.0, unit='kPa/s')
    watchdog_timeout_s: float = param(0.25, 'vent when no valid command came for this long', lo=0.01, hi=60.0,
                                      unit='s')
    max_step_dt_s: float = param(0.1, 'a loop stall counts at most this long for the rate limit', lo=0.001,
                                 hi=10.0, unit='s')
    rate_hz: float = param(50.0, 'rate at which setpoints are written to the device', lo=1.0, hi=1000.0, unit='Hz')
    write_on_command: bool = param(True, 'also write at once when a valid command arrives (lower latency)')
    command_topic: str = param(topics.PRESSURE_CMD, 'PressureCommand input')
    state_topic: str = param(topics.PRESSURE_STATE, 'PressureState output')
    diagnostics_period_s: float = param(1.0, 'period of /diagnostics', lo=0.05, hi=60.0, unit='s')
    reconnect_interval_s: float = param(0.5, 'while the device is gone (unplugged, server down): try to reopen '
                                        'it this often; vented meanwhile', lo=0.01, hi=60.0, unit='s')
    serial: SerialSettings = section(SerialSettings)
    modbus: ModbusSettings = section(ModbusSettings)


def per_channel(values, n, name):
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.size == 1:
        return np.full(n, float(v[0]))
    if v.size != n:
        raise ValueError(f'parameter {name} has {v.size} values; give 1 or n_channels = {n}')
    return v


def build_tracker(s: TrackerSettings):
    """-> (backend, TrackerCore); the backend is not opened yet."""
    backend: TrackerBackend
    if s.backend == 'mtc':
        from chordata_driver.mtc_backend import MtcTrackerBackend
        backend = MtcTrackerBackend(s.mtc.library, s.mtc.calibration_dir, s.mtc.marker_dir, s.mtc.marker_name,
                                    list(s.mtc.streaming_mode), s.mtc.handle_bits, s.mtc.template_index_base,
                                    s.mtc.rotation)
    else:
        from chordata_driver.udp_backend import UdpTrackerBackend
        backend = UdpTrackerBackend(s.udp.host, s.udp.port, s.udp.allowed_sources)
    cal = RigidTransform(s.calibration.translation_m, s.calibration.rotation_xyzw, 'calibration')
    clock = ClockMapper(clock_mode(s), None, s.clock.latency_s)
    plausible = PlausibleVolume(s.plausible.min_m, s.plausible.max_m, 'plausible')
    return backend, TrackerCore(cal, clock, np.asarray(s.tip_offset_m, dtype=float), plausible=plausible,
                                stale_after_s=s.stale_after_s, clock_warn_ms=s.clock.warn_moved_ms)


def clock_mode(s: TrackerSettings):
    """clock.mode with 'auto' resolved: mtc -> arrival (the MicronTracker clock drifts against the host:
    the Air-Surgical driver dropped it for host time), udp -> device (t is Unix time by contract)."""
    if s.clock.mode != 'auto':
        return s.clock.mode
    return 'arrival' if s.backend == 'mtc' else 'device'


def valve_limits(s: ValveSettings):
    """(lo, hi) kPa per channel; ValueError for a wrong count, lo > hi, or hi above rated_max_kpa."""
    n = s.n_channels
    lo = per_channel(s.limits.min_kpa, n, 'limits.min_kpa')
    hi = per_channel(s.limits.max_kpa, n, 'limits.max_kpa')
    if (hi > s.rated_max_kpa).any():
        raise ValueError(f'limits.max_kpa {s.limits.max_kpa} is above rated_max_kpa = {s.rated_max_kpa:g} kPa '
                         '(the rating of the valves and bellows; raise rated_max_kpa only for hardware rated higher)')
    if (lo > hi).any():
        raise ValueError(f'limits.min_kpa {s.limits.min_kpa} is above limits.max_kpa {s.limits.max_kpa}')
    return lo, hi


def build_valves(s: ValveSettings):
    """-> ValveDriver (transport not opened)."""
    n = s.n_channels
    lo, hi = valve_limits(s)
    limits = ValveLimits(lo, hi, max_rate_kpa_s=s.max_rate_kpa_s, watchdog_timeout_s=s.watchdog_timeout_s,
                         max_step_dt_s=s.max_step_dt_s)
    tr: ValveTransport
    if s.backend == 'serial':
        tr = SerialTransport(s.serial.port, s.serial.baudrate, n, s.serial.ack_timeout_s, s.serial.retries)
    elif s.backend == 'modbus':
        m = s.modbus
        tr = ModbusTransport(m.mode, m.host, m.port, m.serial_port, m.baudrate, m.device_id, m.setpoint_address,
                             m.measured_address, m.measured_kind, m.scale, n, m.timeout_s)
    else:
        tr = NullTransport(n)
    return ValveDriver(ValveSafetyCore(limits), tr, s.reconnect_interval_s)
