"""A message as ros2 topic echo prints it (rosidl_runtime_py.message_to_yaml, which pip lacks)."""
import array

import yaml


def _is_msg(value):
    return hasattr(value, 'get_fields_and_field_types')


def to_plain(msg, truncate_length=128, no_arr=False, no_str=False):
    """Fields in declaration order; long sequences and strings cut to truncate_length + '...'."""
    out = {}
    for name, typ in msg.get_fields_and_field_types().items():
        out[name] = _convert(getattr(msg, name), typ, truncate_length, no_arr, no_str)
    return out


def _convert(value, typ, n, no_arr, no_str):
    if _is_msg(value):
        return to_plain(value, n, no_arr, no_str)
    if isinstance(value, (list, tuple, array.array)) or type(value).__module__ == 'numpy' and hasattr(value, 'shape'):
        if no_arr:
            return f'<sequence type: {typ}, length: {len(value)}>'
        vals = list(value)
        items = [_convert(v, typ, n, no_arr, no_str) for v in (vals[:n] if n else vals)]
        return items + ['...'] if n and len(vals) > n else items
    if isinstance(value, str):
        if no_str:
            return f'<string length: {len(value)}>'
        return value[:n] + '...' if n and len(value) > n else value
    if isinstance(value, bytes):
        return list(value)
    if hasattr(value, 'item'):            # numpy scalars in fixed-size arrays
        return value.item()
    return value


class _Dumper(yaml.SafeDumper):
    pass


def message_to_yaml(msg, truncate_length=128, no_arr=False, no_str=False, flow_style=False):
    return yaml.dump(to_plain(msg, truncate_length, no_arr, no_str), Dumper=_Dumper, sort_keys=False,
                     allow_unicode=True, width=2**31, default_flow_style=flow_style)
