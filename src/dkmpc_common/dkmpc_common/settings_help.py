"""The ``--help`` lines of a settings dataclass: one per parameter, from its field metadata (no rclpy)."""
from .settings import leaves


def describe(leaf, default):
    """One line of documentation: type, default, range or choices, unit, meaning."""
    m = leaf.meta
    parts = [m['type']]
    if default is None:
        req = m.get('required')
        if req is True:
            parts.append('required')
        elif req:
            parts.append(f'required for {m["required_by"]} ' + ' | '.join(req))
        else:
            parts.append('no default')
    else:
        parts.append(f'default {default!r}')
    if m.get('choices'):
        parts.append('one of ' + ' | '.join(map(str, m['choices'])))
    elif m.get('lo') is not None or m.get('hi') is not None:
        parts.append(f'range [{"-inf" if m["lo"] is None else m["lo"]}, '
                     f'{"inf" if m["hi"] is None else m["hi"]}]')
    if m.get('unit'):
        parts.append(m['unit'])
    if not m.get('read_only', True):
        parts.append('changeable at run time')
    return f'{leaf.name} ({", ".join(parts)}): {m["desc"]}'


def help_lines(cls, defaults=None):
    obj = defaults if defaults is not None else cls()
    return [describe(leaf, leaf.get(obj)) for leaf in leaves(cls)]
