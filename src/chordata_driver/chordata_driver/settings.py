"""The two nodes' parameter sets and the objects built from them (no rclpy).

Each entry: name -> Spec(default, description, range or choices, required_for).  A default of
None means "no default": the value must come from a parameter file or the command line, and it
is required for the backends in required_for (hardware-specific values: ports, library paths,
calibration).  build_* functions turn a dict of values into the plain-Python objects and raise
ValueError naming every missing or wrong parameter.
"""
from dataclasses import dataclass

import numpy as np

from chordata_driver.tracker_core import ClockMapper, RigidTransform, TrackerCore
from chordata_driver.valve_core import ValveDriver, ValveLimits, ValveSafetyCore
from chordata_driver.valve_transports import ModbusTransport, NullTransport, SerialTransport


@dataclass(frozen=True)
class Spec:
    default: object
    description: str
    range: tuple = None            # (lo, hi) for numbers, or a tuple of allowed strings
    required_for: tuple = ()       # backends for which a None default must be given
    type: str = None               # for None defaults: 'string' | 'double_array' | 'integer' ...


ALL = ('mtc', 'udp', 'serial', 'modbus', 'null')

TRACKER_PARAMS = {
    'backend': Spec(None, 'tracker device: mtc (MicronTracker, libMTC.so) | udp (frames over UDP)',
                    ('mtc', 'udp'), ALL, 'string'),
    'tip_topic': Spec('/chordata/tip', 'PointStamped output, metres in frame_id'),
    'pose_topic': Spec('/chordata/tip_pose', 'PoseStamped output (when publish_pose)'),
    'publish_pose': Spec(False, 'also publish the marker pose as PoseStamped'),
    'frame_id': Spec('chordata_base', 'frame of the published tip'),
    'calibration.translation_m': Spec(None, 'camera origin in chordata_base, metres [x, y, z] '
                                      '(p_base = R p_camera + t)', None, ('mtc', 'udp'), 'double_array'),
    'calibration.rotation_xyzw': Spec(None, 'camera orientation in chordata_base, quaternion [x, y, z, w]',
                                      None, ('mtc', 'udp'), 'double_array'),
    'tip_offset_m': Spec([0.0, 0.0, 0.0], 'tip point in the marker frame, metres (needs orientation)'),
    'clock.mode': Spec('device', 'frame time -> ROS time: device (epoch + t; udp: t is Unix time) | '
                       'estimate (offset from the fastest frames) | arrival', ClockMapper.MODES),
    'clock.latency_s': Spec(0.0, 'estimate/arrival modes: known minimum delivery latency, s', (0.0, 1.0)),
    'read_timeout_s': Spec(0.5, 'wait at most this long for a frame before checking for shutdown, s', (0.01, 10.0)),
    'stale_after_s': Spec(1.0, 'diagnostics warn when no frame arrived for this long, s', (0.01, 60.0)),
    'diagnostics_period_s': Spec(1.0, 'period of /diagnostics, s', (0.05, 60.0)),
    'mtc.library': Spec(None, 'path of libMTC.so', None, ('mtc',), 'string'),
    'mtc.calibration_dir': Spec(None, 'MicronTracker calibration files folder (CalibrationFiles)', None,
                                ('mtc',), 'string'),
    'mtc.marker_dir': Spec(None, 'marker templates folder (Markers)', None, ('mtc',), 'string'),
    'mtc.marker_name': Spec(None, 'name of the tip marker template', None, ('mtc',), 'string'),
    'mtc.streaming_mode': Spec([3, 3, 2], 'Cameras_StreamingModeSet values [frame type, decimation, bit depth] '
                               'from your MTC.h (MTC 4: Alternating, Dec41, Bpp12); [] skips the call'),
    'mtc.handle_bits': Spec(64, 'width of mtHandle in your libMTC.so: 64 (MTC 4, _LINUX64) or 32', (32, 64)),
    'udp.host': Spec('127.0.0.1', 'address to bind (0.0.0.0: every interface)'),
    'udp.port': Spec(5005, 'UDP port to bind (0: a free one, logged at start)', (0, 65535)),
}

VALVE_PARAMS = {
    'backend': Spec(None, 'valve device: serial (microcontroller) | modbus (TCP/RTU controller) | null (dry run)',
                    ('serial', 'modbus', 'null'), ALL, 'string'),
    'autostart': Spec(False, 'configure and activate at start (for ros2 run by hand)'),
    'n_channels': Spec(9, 'number of pressure channels', (1, 32)),
    'limits.min_kpa': Spec([0.0], 'lower limit per channel, kPa (one value: every channel)'),
    'limits.max_kpa': Spec([40.0], 'upper limit per channel, kPa (one value: every channel)'),
    'max_rate_kpa_s': Spec(200.0, 'largest setpoint change per second, kPa/s', (0.1, 100000.0)),
    'watchdog_timeout_s': Spec(0.25, 'vent when no valid command came for this long, s', (0.01, 60.0)),
    'max_step_dt_s': Spec(0.1, 'a loop stall counts at most this long for the rate limit, s', (0.001, 10.0)),
    'rate_hz': Spec(50.0, 'rate at which setpoints are written to the device, Hz', (1.0, 1000.0)),
    'write_on_command': Spec(True, 'also write at once when a valid command arrives (lower latency)'),
    'command_topic': Spec('/chordata/pressure_cmd', 'PressureCommand input'),
    'state_topic': Spec('/chordata/pressure_state', 'PressureState output'),
    'diagnostics_period_s': Spec(1.0, 'period of /diagnostics, s', (0.05, 60.0)),
    'serial.port': Spec(None, 'serial device of the valve microcontroller, e.g. /dev/ttyACM0', None,
                        ('serial',), 'string'),
    'serial.baudrate': Spec(115200, 'baud rate', (1200, 10000000)),
    'serial.ack_timeout_s': Spec(0.02, 'wait this long for an ACK before resending, s', (0.001, 5.0)),
    'serial.retries': Spec(2, 'resends of a frame before it counts as lost', (0, 20)),
    'modbus.mode': Spec('tcp', 'tcp | rtu', ('tcp', 'rtu')),
    'modbus.host': Spec('', 'controller address (mode tcp; required there)'),
    'modbus.port': Spec(502, 'TCP port (mode tcp)', (1, 65535)),
    'modbus.serial_port': Spec('', 'serial device (mode rtu; required there)'),
    'modbus.baudrate': Spec(19200, 'baud rate (mode rtu)', (1200, 10000000)),
    'modbus.device_id': Spec(1, 'Modbus unit / device id', (0, 247)),
    'modbus.setpoint_address': Spec(0, 'first holding register of the setpoints (one per channel)', (0, 65535)),
    'modbus.measured_address': Spec(0, 'first register of the measured pressures', (0, 65535)),
    'modbus.measured_kind': Spec('input', 'measured pressures in input | holding registers, or none',
                                 ('input', 'holding', 'none')),
    'modbus.scale': Spec(100.0, 'register counts per kPa (100: 0.01 kPa per count)', (1e-6, 1e6)),
    'modbus.timeout_s': Spec(0.5, 'Modbus request timeout, s', (0.001, 10.0)),
}


def check(specs, values):
    """ValueError listing every required parameter that is missing and every value out of range."""
    errors = []
    backend = values.get('backend')
    for name, s in specs.items():
        v = values.get(name)
        if v is None:
            if backend is None and name == 'backend' or backend in s.required_for:
                why = f' (backend {backend})' if name != 'backend' else ''
                errors.append(f'parameter {name} is required{why}: {s.description}')
            continue
        if isinstance(s.range, tuple) and s.range and isinstance(s.range[0], str):
            if v not in s.range:
                errors.append(f'parameter {name} = {v!r}: must be one of {", ".join(s.range)}')
        elif s.range is not None and not (s.range[0] <= v <= s.range[1]):
            errors.append(f'parameter {name} = {v!r}: must be within [{s.range[0]}, {s.range[1]}]')
    if errors:
        raise ValueError('; '.join(errors))


def per_channel(values, n, name):
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.size == 1:
        return np.full(n, float(v[0]))
    if v.size != n:
        raise ValueError(f'parameter {name} has {v.size} values; give 1 or n_channels = {n}')
    return v


def build_tracker(values):
    """-> (backend, TrackerCore); the backend is not opened yet."""
    check(TRACKER_PARAMS, values)
    if values['backend'] == 'mtc':
        from chordata_driver.mtc_backend import MtcTrackerBackend
        backend = MtcTrackerBackend(values['mtc.library'], values['mtc.calibration_dir'],
                                    values['mtc.marker_dir'], values['mtc.marker_name'],
                                    list(values['mtc.streaming_mode']), int(values['mtc.handle_bits']))
    else:
        from chordata_driver.udp_backend import UdpTrackerBackend
        backend = UdpTrackerBackend(values['udp.host'], values['udp.port'])
    cal = RigidTransform(values['calibration.translation_m'], values['calibration.rotation_xyzw'],
                         'parameter calibration.*')
    tip = np.asarray(values['tip_offset_m'], dtype=float)
    if tip.shape != (3,):
        raise ValueError(f'parameter tip_offset_m needs 3 values, got {tip.tolist()}')
    clock = ClockMapper(values['clock.mode'], None, values['clock.latency_s'])
    return backend, TrackerCore(cal, clock, tip)


def build_valves(values):
    """-> ValveDriver (transport not opened)."""
    check(VALVE_PARAMS, values)
    n = int(values['n_channels'])
    limits = ValveLimits(per_channel(values['limits.min_kpa'], n, 'limits.min_kpa'),
                         per_channel(values['limits.max_kpa'], n, 'limits.max_kpa'),
                         max_rate_kpa_s=values['max_rate_kpa_s'],
                         watchdog_timeout_s=values['watchdog_timeout_s'],
                         max_step_dt_s=values['max_step_dt_s'])
    b = values['backend']
    if b == 'serial':
        tr = SerialTransport(values['serial.port'], values['serial.baudrate'], n,
                             values['serial.ack_timeout_s'], values['serial.retries'])
    elif b == 'modbus':
        tr = ModbusTransport(values['modbus.mode'], values['modbus.host'], values['modbus.port'],
                             values['modbus.serial_port'], values['modbus.baudrate'], values['modbus.device_id'],
                             values['modbus.setpoint_address'], values['modbus.measured_address'],
                             values['modbus.measured_kind'], values['modbus.scale'], n, values['modbus.timeout_s'])
    else:
        tr = NullTransport(n)
    return ValveDriver(ValveSafetyCore(limits), tr)


def parse_cli(prog, doc, specs, argv):
    """argparse over the non-ROS arguments: --help prints the node's parameters and exits."""
    import argparse
    lines = []
    for name, s in specs.items():
        default = 'REQUIRED' if s.default is None else repr(s.default)
        lines.append(f'  {name} (default {default}): {s.description}')
    parser = argparse.ArgumentParser(
        prog=prog, description=doc, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='parameters (set with --ros-args -p NAME:=VALUE or --params-file FILE.yaml):\n'
        + '\n'.join(lines))
    return parser.parse_args(argv)
