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


class FieldError(ValueError):
    pass


def set_message_fields(msg, values, now_ns=None, path=''):
    """Fill msg from a dict (YAML text read by yaml.safe_load), as rosidl_runtime_py does for ros2 topic pub
    and service call: nested messages from dicts, sequences of messages from lists of dicts; 'now' for a
    builtin_interfaces/Time field and 'auto' for a std_msgs/Header stamp it with this clock."""
    if values is None:
        return msg
    if not isinstance(values, dict):
        raise FieldError(f'{path or "the message"} takes a mapping of field names, not {values!r}')
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        where = f'{path}.{name}' if path else name
        if name not in fields:
            raise FieldError(f"{type(msg).__name__} has no field '{where}' (it has: {', '.join(fields)})")
        current = getattr(msg, name)
        typ = fields[name]
        try:
            if _is_msg(current):
                setattr(msg, name, _message_value(current, value, typ, now_ns, where))
            elif typ.startswith('sequence<') or typ.endswith(']'):
                inner = _element_class(msg, name)
                if inner is not None:
                    setattr(msg, name, [set_message_fields(inner(), v, now_ns, f'{where}[{i}]')
                                        for i, v in enumerate(value or [])])
                else:
                    setattr(msg, name, value)
            else:
                setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as e:
            if isinstance(e, FieldError):
                raise
            raise FieldError(f"field '{where}' ({typ}) cannot be {value!r}: {e}") from None
    return msg


def _message_value(current, value, typ, now_ns, where):
    cls = type(current)
    if value in ('now', 'auto') and now_ns is not None:
        sec, nsec = divmod(now_ns, 1_000_000_000)
        if typ == 'builtin_interfaces/Time' and value == 'now':
            return cls(sec=sec, nanosec=nsec)
        if typ == 'std_msgs/Header' and value == 'auto':
            stamp = type(current.stamp)(sec=sec, nanosec=nsec)
            return cls(stamp=stamp, frame_id='')
    return set_message_fields(cls(), value, now_ns, where)


def _element_class(msg, name):
    """The message class of a sequence field's elements, or None for a sequence of primitives."""
    slot_types = getattr(type(msg), 'SLOT_TYPES', ())
    slots = list(msg.get_fields_and_field_types())
    if name not in slots or len(slot_types) != len(slots):
        return None
    st = slot_types[slots.index(name)]
    inner = getattr(st, 'value_type', None)
    if inner is None or not hasattr(inner, 'namespaces'):
        return None
    import importlib
    mod = importlib.import_module('.'.join(inner.namespaces))
    return getattr(mod, inner.name)
