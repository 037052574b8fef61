"""ROS 2 parameter files (``<node>: ros__parameters: ...``) read flat and layered onto settings (no rclpy)."""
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
