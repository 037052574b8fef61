"""Settings dataclasses with documented fields: the one source of a node's parameters (no rclpy).

    @dataclass
    class Limits:
        max_kpa: list = param([40.0], 'upper limit per channel', lo=0.0, hi=40.0, unit='kPa')

    @dataclass
    class ValveSettings:
        backend: str = param(None, 'serial | null', type='string', choices=('serial', 'null'),
                             required=True)
        rate_hz: float = param(50.0, 'write rate', lo=1.0, hi=1000.0, unit='Hz')
        limits: Limits = section(Limits)          # parameters limits.max_kpa, ...

    s = from_flat(ValveSettings, {'backend': 'null', 'limits.max_kpa': [20.0]}, where='valves')

Field metadata (all optional but desc): unit; lo, hi (every number, also each number of a list);
choices; length (a list of exactly that many values); type (only for a field without a default:
'string', 'double', 'integer', 'bool', 'double_array', 'integer_array', 'string_array');
required (True, or the values of the field named required_by for which a missing value is an
error); read_only (default True: the value is read at start; False: changeable at run time, validated
the same way); fixed (why a read-only field cannot change while the node runs: the refusal says it).
A settings class may map old parameter names to new ones (``RENAMED = {'duration': 'duration_s'}``):
an old name is refused naming the new one.
Other keys (e.g. estimate) are kept for the owner.  A node declares its ROS parameters from these
(dkmpc_ros.params), ROS parameter files are read and layered onto them (params_files.py),
each node's config/*.yaml defaults file is written from them (./dkmpc config), and ``--help``
lists them (settings_help.py), so a default lives in one place.
"""
from __future__ import annotations

import copy
import dataclasses
import difflib
import math

# the ROS parameter types a setting can have (its field's metadata 'type')
PARAMETER_TYPES = ('bool', 'integer', 'double', 'string', 'double_array', 'integer_array', 'string_array')


class SettingsError(ValueError):
    """A setting that cannot be used (the message names it and says why)."""


def param(default, desc, *, lo=None, hi=None, unit='', choices=None, length=None, type=None,
          required=None, required_by='backend', read_only=True, fixed=None, **extra):
    """A dataclass field with its documentation (see the module docstring)."""
    meta = dict(desc=desc, lo=lo, hi=hi, unit=unit, choices=tuple(choices) if choices else None,
                length=length, type=type or parameter_type_of(default), required=required,
                required_by=required_by, read_only=read_only, fixed=fixed, **extra)
    if meta['type'] is None:
        raise TypeError(f'param({default!r}, {desc!r}): a field without a default needs type=')
    if meta['type'] not in PARAMETER_TYPES:
        raise TypeError(f'param({default!r}, {desc!r}): type={meta["type"]!r} is none of {", ".join(PARAMETER_TYPES)}')
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda d=tuple(default): list(d), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def section(cls, desc=''):
    """A nested settings dataclass: its fields become parameters 'name.field'."""
    return dataclasses.field(default_factory=cls, metadata=dict(section=True, desc=desc))


def parameter_type_of(value):
    """The parameter type of a default value (None for None)."""
    if value is None:
        return None
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'integer'
    if isinstance(value, float):
        return 'double'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, (list, tuple)):
        if value and all(isinstance(v, str) for v in value):
            return 'string_array'
        if value and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            return 'integer_array'
        return 'double_array'
    raise TypeError(f'no parameter type for {value!r}')


@dataclasses.dataclass(frozen=True)
class Leaf:
    """One parameter: its dotted name, the field and the dataclass instance path to it."""
    name: str
    field: dataclasses.Field
    path: tuple

    @property
    def meta(self):
        return self.field.metadata

    @property
    def type(self):
        return self.field.metadata['type']

    def get(self, obj):
        for part in self.path[:-1]:
            obj = getattr(obj, part)
        return getattr(obj, self.path[-1])

    def set(self, obj, value):
        for part in self.path[:-1]:
            obj = getattr(obj, part)
        setattr(obj, self.path[-1], value)


def leaves(cls, prefix='', path=()):
    """Every parameter of a settings dataclass (or instance), sections flattened, in field order."""
    out = []
    for f in dataclasses.fields(cls):
        if f.metadata.get('section'):
            out.extend(leaves(f.default_factory, f'{prefix}{f.name}.', path + (f.name,)))
        elif 'desc' in f.metadata:
            out.append(Leaf(prefix + f.name, f, path + (f.name,)))
    return out


def fixed_reason(leaf):
    """Why a read-only parameter cannot change while its node runs (its ``fixed``, or by its kind)."""
    if leaf.meta.get('fixed'):
        return leaf.meta['fixed']
    if leaf.name == 'topic' or leaf.name.endswith('_topic'):
        return 'publishers and subscriptions are made at start (restart the node, or remap the topic)'
    return f'it is read once at start (restart the node with -p {leaf.name}:=VALUE)'


def renamed(cls):
    """{old name: new name} of a settings class (its RENAMED), sections' included with their prefix."""
    out = dict(getattr(cls, 'RENAMED', {}))
    for f in dataclasses.fields(cls):
        if f.metadata.get('section'):
            out.update({f'{f.name}.{k}': f'{f.name}.{v}' for k, v in renamed(f.default_factory).items()})
    return out


def names(cls):
    return [leaf.name for leaf in leaves(cls)]


def closest(name, known):
    """' (did you mean X?)' for the closest known name, or ''."""
    match = difflib.get_close_matches(name, list(known), n=1, cutoff=0.5)
    return f' (did you mean {match[0]}?)' if match else ''


def unknown_error(unknown, known, where, what='parameter', renames=None):
    renames = renames or {}
    parts = [f'{n!r} (renamed: it is {renames[n]} now)' if n in renames else f'{n!r}{closest(n, known)}'
             for n in sorted(unknown)]
    return SettingsError(f'{where}: unknown {what}{"s" if len(parts) > 1 else ""} {", ".join(parts)}')


def _num(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def coerce(name, meta, value):
    """The value in its field's type (an int where a float goes is fine), or SettingsError."""
    ptype = meta['type']
    if value is None:
        return None
    if hasattr(value, 'tolist'):              # numpy arrays / array.array from rclpy
        value = value.tolist()
    if ptype == 'bool':
        if not isinstance(value, bool):
            raise SettingsError(f'{name} must be true or false, got {value!r}')
        return value
    if ptype == 'integer':
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not (isinstance(value, int) and not isinstance(value, bool)):
            raise SettingsError(f'{name} must be an integer, got {value!r}')
        return value
    if ptype == 'double':
        if not _num(value):
            raise SettingsError(f'{name} must be a number, got {value!r}')
        return float(value)
    if ptype == 'string':
        if not isinstance(value, str):
            raise SettingsError(f'{name} must be a string, got {value!r}')
        return value
    if _num(value) and ptype in ('double_array', 'integer_array'):
        value = [value]                       # one number: one value for every channel / axis
    if not isinstance(value, (list, tuple)):
        raise SettingsError(f'{name} must be a list, e.g. [{value!r}], got {value!r}')
    value = list(value)
    if ptype == 'string_array':
        if not all(isinstance(v, str) for v in value):
            raise SettingsError(f'{name} must be a list of strings, got {value!r}')
        return value
    if not all(_num(v) for v in value):
        raise SettingsError(f'{name} must be a list of numbers, got {value!r}')
    if ptype == 'integer_array':
        if not all(float(v).is_integer() for v in value):
            raise SettingsError(f'{name} must be a list of integers, got {value!r}')
        return [int(v) for v in value]
    return [float(v) for v in value]


def check_value(name, meta, value):
    """The coerced value, or SettingsError naming the field (range, choices, length, finite)."""
    value = coerce(name, meta, value)
    if value is None:
        return None
    if meta.get('choices') and value not in meta['choices']:
        raise SettingsError(f'{name} = {value!r}: choose one of {", ".join(map(str, meta["choices"]))}'
                            f'{closest(str(value), map(str, meta["choices"]))}')
    if meta.get('length') is not None and len(value) != meta['length']:
        raise SettingsError(f'{name} needs {meta["length"]} values, got {len(value)}: {value!r}')
    numbers = value if isinstance(value, list) else [value]
    lo, hi, unit = meta.get('lo'), meta.get('hi'), meta.get('unit') or ''
    for x in numbers:
        if not _num(x):
            continue
        if not math.isfinite(x) or (lo is not None and x < lo) or (hi is not None and x > hi):
            rng = f'[{"-inf" if lo is None else lo}, {"inf" if hi is None else hi}]'
            raise SettingsError(f'{name} = {x!r} is outside {rng}{" " + unit if unit else ""}')
    return value


def validate(obj, where='settings'):
    """Check and coerce every field of a settings instance in place; SettingsError lists every problem."""
    errors = []
    for leaf in leaves(obj):
        try:
            leaf.set(obj, check_value(leaf.name, leaf.meta, leaf.get(obj)))
        except SettingsError as e:
            errors.append(str(e))
    for leaf in leaves(obj):
        req = leaf.meta.get('required')
        if req is None or leaf.get(obj) is not None:
            continue
        key = leaf.meta.get('required_by')
        by = getattr(obj, key, None) if key else None
        if req is True:
            errors.append(f'{leaf.name} is required: {leaf.meta["desc"]}')
        elif by in req:
            errors.append(f'{leaf.name} is required ({key} {by}): {leaf.meta["desc"]}')
    if errors:
        raise SettingsError(f'{where}: ' + '; '.join(errors))
    return obj


def from_flat(cls, values, where='settings', base=None):
    """A validated instance: ``base`` (or the defaults) with {'dotted.name': value} applied."""
    obj = copy.deepcopy(base) if base is not None else cls()
    by_name = {leaf.name: leaf for leaf in leaves(cls)}
    unknown = set(values) - set(by_name)
    if unknown:
        raise unknown_error(unknown, by_name, where, renames=renamed(cls))
    for name, value in values.items():
        by_name[name].set(obj, value)
    return validate(obj, where)


def to_flat(obj):
    return {leaf.name: leaf.get(obj) for leaf in leaves(obj)}
