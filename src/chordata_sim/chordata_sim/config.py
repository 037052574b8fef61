"""The simulator's parameters: a dataclass tree with a documented default for every value.

``SimConfig()`` holds the defaults (``config/sim.yaml`` is written from them: ./dkmpc config);
``SimConfig.from_yaml(path)`` reads either a plain file with the sections ``arm``,
``pneumatics``, ``tracker``, ``integrator`` (and ``rod``) at the top, or a ROS 2 parameter file
(``<node>: ros__parameters: {...}``) with the same sections among the node's parameters.
Every field carries metadata: its unit, its physical meaning, whether the value is an
estimate, and the range a validator accepts.  The node declares its ROS parameters from the
same metadata (dkmpc_ros.params), so the two never drift apart.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from dkmpc_common.settings import SettingsError, param, section, validate

from .rod_config import RodConfig

N_SEGMENTS = 3
N_CHANNELS = 9


class ConfigError(SettingsError):
    """A parameter value or file that the simulator cannot use (the message names it)."""


def _p(default, desc, lo=None, hi=None, unit='', estimate=True, length=None):
    """A documented field (dkmpc_common.settings.param) that also says whether its value is an estimate."""
    return param(default, desc, lo=lo, hi=hi, unit=unit, length=length, estimate=estimate)


@dataclass
class ArmConfig:
    """Geometry, masses and stiffness of the three segments (index 0 = base segment)."""
    segment_lengths_m: list = _p(
        [0.160, 0.150, 0.140], 'backbone (spine) length of each segment, base to tip; the paper '
        'gives only the total of 450 mm, the split is estimated from the tapered design',
        0.01, 1.0, 'm', length=N_SEGMENTS)
    bellows_radius_m: list = _p(
        [0.040, 0.033, 0.026], 'radius of the circle on which the three bellows of a segment '
        'sit (moment arm of a bellows force about the central pivot); tapered', 0.002, 0.2, 'm',
        length=N_SEGMENTS)
    bellows_area_m2: list = _p(
        [7.0e-4, 4.9e-4, 3.1e-4], 'effective area of one bellows (force = area * gauge '
        'pressure); about 30, 25, 20 mm diameter bellows', 1e-6, 1e-2, 'm^2', length=N_SEGMENTS)
    bellows_phase_deg: list = _p(
        [0.0, 0.0, 0.0], 'angle of the first bellows of each segment from the base x axis, '
        'about z; the other two sit at +120 and +240 degrees', -360.0, 360.0, 'deg',
        estimate=False, length=N_SEGMENTS)
    segment_mass_kg: list = _p(
        [0.30, 0.22, 0.15], 'distributed mass of each segment (bellows, spine, tubing), '
        'lumped at the middle of its arc', 0.0, 5.0, 'kg', length=N_SEGMENTS)
    platform_mass_kg: list = _p(
        [0.08, 0.06, 0.05], 'mass of the platform at the end of each segment (the last one '
        'includes the tip flange and the tracker marker)', 0.0, 5.0, 'kg', length=N_SEGMENTS)
    bending_stiffness_nm_per_rad: list = _p(
        [4.0, 2.4, 1.3], 'bending stiffness of each segment at zero pressure (bellows walls '
        'and spine), moment per radian of segment bending angle', 0.01, 100.0, 'N m/rad',
        length=N_SEGMENTS)
    stiffening_per_rad2: float = _p(
        1.5, 'progressive stiffening of the bellows with bending: stiffness * (1 + c theta^2)',
        0.0, 50.0, '1/rad^2')
    pressure_stiffening: float = _p(
        0.2, 'relative increase of a segment\'s bending stiffness when all three of its bellows '
        'are at the maximum pressure (gas-spring effect), linear in their mean pressure',
        0.0, 5.0, '')
    damping_ratio: float = _p(
        0.15, 'modal damping ratio of the mechanical modes (silicone bellows are lightly '
        'damped)', 0.005, 2.0, '')
    gravity_mps2: float = _p(9.81, 'gravitational acceleration', 0.0, 20.0, 'm/s^2', estimate=False)
    mount_tilt_deg: float = _p(
        0.0, 'tilt of the base axis from the vertical, about base x (0: the arm hangs straight '
        'down, gravity along +z; 90: it sticks out horizontally and sags towards +y)',
        0.0, 90.0, 'deg', estimate=False)
    payload_kg: float = _p(0.0, 'point mass carried at the tip (end effector or load)',
                           0.0, 2.0, 'kg', estimate=False)
    tip_offset_m: float = _p(0.0, 'marker offset from the end of the last segment along its '
                             'axis', 0.0, 0.2, 'm', estimate=False)


@dataclass
class PneumaticsConfig:
    """Valves, lines and bellows of the nine channels (channel 3*s + j: segment s, bellows j)."""
    pressure_min_kpa: float = _p(0.0, 'lowest pressure the valves can set (gauge)', -100.0, 1000.0,
                                 'kPa', estimate=False)
    pressure_max_kpa: float = _p(40.0, 'highest pressure the valves can set (gauge)', 0.0, 1000.0,
                                 'kPa', estimate=False)
    tau_fill_s: float = _p(0.12, 'time constant of the first-order pressure response when a '
                           'channel fills (valve flow, tube and bellows volume)', 0.001, 5.0, 's')
    tau_vent_s: float = _p(0.16, 'time constant when a channel vents (slower: less pressure '
                           'difference to atmosphere)', 0.001, 5.0, 's')
    dead_time_s: float = _p(0.02, 'transport delay from a command to the start of the pressure '
                            'response (valve electronics and tube)', 0.0, 1.0, 's')
    hysteresis_widths_kpa: list = _p(
        [0.0, 0.5, 1.0, 1.5], 'half-widths of the play operators of the bellows hysteresis '
        '(Prandtl-Ishlinskii model on the effective pressure)', 0.0, 20.0, 'kPa')
    hysteresis_weights: list = _p(
        [0.55, 0.15, 0.15, 0.15], 'weights of those play operators (they sum to 1); the loop '
        'is about 2*sum(w*r) = 0.9 kPa wide, 2.3 % of the range', 0.0, 1.0, '')
    sensor_noise_kpa: float = _p(0.05, 'RMS noise of the pressure sensors (reported pressures '
                                 'only; it does not act on the arm)', 0.0, 10.0, 'kPa')


@dataclass
class TrackerConfig:
    """The stereo camera (MicronTracker H3-60) that sees the tip marker."""
    rate_hz: float = _p(20.0, 'frame rate of the tracker (tip samples per second)', 0.1, 1000.0,
                        'Hz', estimate=False)
    noise_std_m: float = _p(2.5e-4, 'measurement noise per axis (Gaussian, white), RMS', 0.0,
                            0.05, 'm')
    latency_s: float = _p(0.05, 'delay from the measurement (the stamp) to the delivery of a '
                          'sample, about one frame', 0.0, 2.0, 's')
    dropout_rate: float = _p(0.01, 'probability that a frame starts a dropout (marker not seen)',
                             0.0, 0.9, '')
    dropout_mean_frames: float = _p(1.5, 'mean length of a dropout in frames (geometric)',
                                    1.0, 100.0, 'frames')
    stall_rate: float = _p(0.0, 'probability that a frame starts a stall of the delivery (a starved '
                           'driver or host): that frame and the next ones come late and together, in order; '
                           '0: none', 0.0, 1.0, '', estimate=False)
    stall_max_frames: int = _p(3, 'a stall holds its first frame back 1 to this many periods (uniform), '
                               'each later frame one period less', 1, 100, 'frames', estimate=False)
    bias_m: list = _p(
        [0.0, 0.0, 0.0], 'constant calibration error added to every reported tip sample (x, y, z '
        'in chordata_base), after the true tip and before the noise; 0: a calibrated tracker',
        -0.1, 0.1, 'm', estimate=False, length=3)


@dataclass
class IntegratorConfig:
    """Numerics (not physics)."""
    substep_s: float = _p(0.025, 'fixed internal step: the linear parts are discretised '
                          'exactly, the nonlinear statics are held over a step; a divisor of the '
                          'tracker period keeps samples on the step grid', 1e-4, 0.05, 's',
                          estimate=False)


SECTIONS = {'arm': ArmConfig, 'pneumatics': PneumaticsConfig, 'tracker': TrackerConfig,
            'integrator': IntegratorConfig, 'rod': RodConfig}


@dataclass
class SimConfig:
    arm: ArmConfig = section(ArmConfig)
    pneumatics: PneumaticsConfig = section(PneumaticsConfig)
    tracker: TrackerConfig = section(TrackerConfig)
    integrator: IntegratorConfig = section(IntegratorConfig)
    rod: RodConfig = section(RodConfig)          # plant 'rod' only (rod_config.py)

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d, where='config'):
        """Defaults overridden by a nested dict {section: {name: value}}; validated."""
        if d is None:
            d = {}
        if not isinstance(d, dict):
            raise ConfigError(f'{where}: expected a mapping of sections, got {type(d).__name__}')
        unknown = sorted(set(d) - set(SECTIONS))
        if unknown:
            raise ConfigError(f'{where}: unknown section(s) {unknown}; known: {sorted(SECTIONS)}')
        cfg = cls()
        for sec, values in d.items():
            if values is None:
                continue
            if not isinstance(values, dict):
                raise ConfigError(f'{where}: section {sec!r} must be a mapping')
            obj = getattr(cfg, sec)
            names = {f.name for f in dataclasses.fields(obj)}
            bad = sorted(set(values) - names)
            if bad:
                raise ConfigError(f'{where}: unknown parameter(s) {[sec + "." + b for b in bad]}; '
                                  f'known in {sec}: {sorted(names)}')
            for k, v in values.items():
                setattr(obj, k, v)
        cfg.validate(where)
        return cfg

    @classmethod
    def from_yaml(cls, path):
        import yaml
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as e:
            raise ConfigError(f'cannot read simulator config {path}: {e}') from e
        try:
            data = yaml.safe_load(text) or {}
        except yaml.YAMLError as e:
            raise ConfigError(f'{path}: not valid YAML: {e}') from e
        return cls.from_dict(extract_sections(data, str(path)), where=str(path))

    def to_dict(self):
        return dataclasses.asdict(self)

    def with_overrides(self, flat):
        """A copy with {'section.name': value} overrides (the ROS parameter names)."""
        d = self.to_dict()
        for key, v in flat.items():
            sec, _, name = key.partition('.')
            if sec not in d or name not in d[sec]:
                raise ConfigError(f'unknown simulator parameter {key!r}')
            d[sec][name] = v
        return SimConfig.from_dict(d, where='overrides')

    # -- validation ---------------------------------------------------------------------------
    def validate(self, where='config'):
        try:
            validate(self, where)      # every field: type, range, length (from its metadata)
        except SettingsError as e:
            raise ConfigError(str(e)) from None
        pn = self.pneumatics
        if pn.pressure_max_kpa <= pn.pressure_min_kpa:
            raise ConfigError(f'{where}: pneumatics.pressure_max_kpa must exceed pressure_min_kpa')
        if len(pn.hysteresis_widths_kpa) != len(pn.hysteresis_weights) or not pn.hysteresis_weights:
            raise ConfigError(f'{where}: pneumatics.hysteresis_widths_kpa and hysteresis_weights '
                              f'need the same (nonzero) number of values')
        if abs(sum(pn.hysteresis_weights) - 1.0) > 1e-6:
            raise ConfigError(f'{where}: pneumatics.hysteresis_weights must sum to 1, '
                              f'they sum to {sum(pn.hysteresis_weights)}')
        period = 1.0 / self.tracker.rate_hz
        if self.integrator.substep_s > period + 1e-12:
            raise ConfigError(f'{where}: integrator.substep_s ({self.integrator.substep_s}) must '
                              f'not exceed the tracker period ({period})')
        return self


def extract_sections(data, where):
    """The simulator sections from a plain config or from a ROS 2 parameter file."""
    if not isinstance(data, dict):
        raise ConfigError(f'{where}: expected a mapping at the top level')
    if set(data) & set(SECTIONS):
        return {k: v for k, v in data.items() if k in SECTIONS}
    for node in data.values():
        if isinstance(node, dict) and 'ros__parameters' in node:
            params = node['ros__parameters'] or {}
            return {k: v for k, v in params.items() if k in SECTIONS}
    raise ConfigError(f'{where}: no simulator sections ({", ".join(SECTIONS)}) found, neither at '
                      f'the top level nor under <node>: ros__parameters')


def parameter_table():
    """(name, default, unit, estimate, lo, hi, description) for every physical parameter."""
    rows = []
    defaults = SimConfig()
    for sec in SECTIONS:
        obj = getattr(defaults, sec)
        for f in dataclasses.fields(obj):
            m = f.metadata
            rows.append((f'{sec}.{f.name}', getattr(obj, f.name), m['unit'], m['estimate'],
                         m['lo'], m['hi'], m['desc']))
    return rows
