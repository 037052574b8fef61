"""ROS 2 parameter files (``<node>: ros__parameters: ...``) read flat, layered onto settings, and written
from settings dataclasses (tools/gen_config.py writes the defaults files with it) (no rclpy)."""
from pathlib import Path

from .settings import SettingsError, from_flat


def flatten(nested, prefix=''):
    """{'a': {'b': 1}} -> {'a.b': 1} (how ROS parameter files nest dotted names)."""
    out = {}
    for k, v in (nested or {}).items():
        if isinstance(v, dict):
            out.update(flatten(v, f'{prefix}{k}.'))
        else:
            out[f'{prefix}{k}'] = v
    return out


def read_params_file(path, node_name, plain_ok=False):
    """The flat parameters a ROS 2 parameter file gives node ``node_name`` ('/**' entries included).

    plain_ok: a file without any ``ros__parameters`` is read as a plain (nested) mapping."""
    import yaml
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise SettingsError(f'cannot read parameter file {path}: {e}') from e
    if not isinstance(data, dict):
        raise SettingsError(f'{path}: not a ROS 2 parameter file (expected <node>: ros__parameters: ...)')
    if plain_ok and not any(isinstance(v, dict) and 'ros__parameters' in v for v in data.values()):
        return flatten(data)
    flat, found = {}, False
    for key, entry in data.items():
        if str(key).lstrip('/') in ('**', node_name) or str(key).endswith('/' + node_name):
            if not isinstance(entry, dict) or 'ros__parameters' not in entry:
                raise SettingsError(f'{path}: {key}: expected ros__parameters')
            flat.update(flatten(entry['ros__parameters']))
            found = True
    if not found:
        raise SettingsError(f'{path}: no parameters for node {node_name!r} (keys: {", ".join(map(str, data))})')
    return flat


def from_params_files(cls, paths, node_name, overrides=None, where=None):
    """Defaults, then each parameter file in turn (later wins), then overrides: as the node layers them."""
    flat = {}
    for p in paths:
        flat.update(read_params_file(p, node_name))
    flat.update(overrides or {})
    return from_flat(cls, flat, where or node_name)


# -- writing: a complete defaults file from settings dataclasses ----------------------------------

_RCL_WORDS = {'y', 'n', 'yes', 'no', 'on', 'off', 'true', 'false', 'null', '~', ''}
WIDTH = 100


def yaml_value(value):
    """One default as YAML text that both PyYAML and rcl read back as the same value and type."""
    import json
    import math

    import yaml
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return '.nan' if math.isnan(value) else ('-.inf' if value < 0 else '.inf')
        text = repr(value)
        if 'e' in text and '.' not in text.split('e')[0]:       # 1e-05 is a string to YAML 1.1
            mantissa, exp = text.split('e')
            text = f'{mantissa}.0e{exp}'
        return text
    if isinstance(value, str):
        plain = (value.lower() not in _RCL_WORDS and value.strip() == value
                 and not any(c in value for c in ':#,[]{}&*!|>\'"%@`')
                 and yaml.safe_load(value) == value)
        return value if plain else json.dumps(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(yaml_value(v) for v in value) + ']'
    raise TypeError(f'no YAML text for {value!r}')


def _comment(text, indent):
    import textwrap
    return [indent + '# ' + line for line in textwrap.wrap(' '.join(text.split()), WIDTH - len(indent) - 2)]


def _field_lines(obj, indent, commented=(), prefix=''):
    import dataclasses
    lines = []
    for f in dataclasses.fields(obj):
        m = f.metadata
        if m.get('section'):
            sub = getattr(obj, f.name)
            doc = (type(sub).__doc__ or '').strip().split('\n\n')[0]
            if doc.startswith(type(sub).__name__ + '('):         # dataclass's own: the signature
                doc = ''
            doc = m.get('desc') or doc
            body = _field_lines(sub, indent + '  ', commented, f'{prefix}{f.name}.')
            lines += _comment(doc, indent) if doc else []
            if all(line.lstrip().startswith('#') for line in body):     # no value to give: all comments
                lines += [f'{indent}# {f.name}:'] + body
            else:
                lines += [f'{indent}{f.name}:'] + body
        elif 'desc' in m:
            value = getattr(obj, f.name)
            unit = f' [{m["unit"]}]' if m.get('unit') else ''
            if value is None:
                why = 'required' if m.get('required') is True else (
                    f'required for {m["required_by"]} {" | ".join(map(str, m["required"]))}' if m.get('required')
                    else 'unset')
                lines += _comment(f'{f.name}: ({why}, no default) {m["desc"]}{unit}', indent)
            else:
                line = f'{f.name}: {yaml_value(value)}'
                if prefix + f.name in commented:
                    line = f'# {line}    (the default; not set by this file)'
                lines += _comment(m['desc'] + unit, indent) + [indent + line]
    return lines


def render_params_file(instances, header='', key='/**', commented=()):
    """A ROS 2 parameter file (``key: ros__parameters: ...``) of every field of the settings
    ``instances`` (their values: pass the dataclasses' defaults), each with its description and unit as a
    comment; a field without a value, or named in ``commented`` (dotted names), is a comment that says
    so.  ``key`` '/**' loads under any node name and namespace (a node refuses a key that names none of
    its parameters)."""
    lines = [line.rstrip() for line in _comment_block(header)]
    lines += [f'{key}:', '  ros__parameters:']
    for obj in instances:
        lines += _field_lines(obj, '    ', set(commented))
    return '\n'.join(lines) + '\n'


def _comment_block(text):
    return ['# ' + line if line else '#' for line in text.strip('\n').split('\n')] if text.strip() else []
