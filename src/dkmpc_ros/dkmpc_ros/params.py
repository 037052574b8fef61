"""Declare a settings dataclass as a node's parameters and read it back, validated (ROS glue).

    self.settings = declare_settings(self, MPCSettings)      # -p horizon:=20, --params-file ...

Every field becomes one parameter with its description, unit, range or choices, and read-only
unless its metadata says read_only=False.  Values are typed by the settings (an integer where a
number goes is fine; a wrong type is one line naming the parameter), checked against their ranges,
and an override that names no declared parameter (a typo: -p horizn:=20) is refused, naming the
closest known name (or, for a renamed one, its new name).

Run time (ros2 param set, the SetParameters service): a change of a writable field is checked by the
same code as at start and refused with the same one-line text ('mpc: q = -1.0 is outside [0.0,
inf]'); a read-only one is refused saying why (its metadata's ``fixed``).  ``on_change(new, names)``
(the node's) then gets the whole new settings instance and the names that changed; it builds what
the change needs and may refuse it by raising ValueError.  rclpy checks a descriptor's read-only flag
and range before any callback, in its own words ("Trying to set a read-only parameter: q."), so the
node's two set_parameters entry points check first, in ours.
"""
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterValueException, ParameterUninitializedException

from dkmpc_common.settings import SettingsError, check_value, fixed_reason, from_flat, leaves, renamed, unknown_error

# declared by rclpy itself, or by the lifecycle node
BUILTIN = ('use_sim_time', 'start_type_description_service')


def descriptor(leaf):
    m = leaf.meta
    text = m['desc'] + (f' [{m["unit"]}]' if m.get('unit') else '')
    # dynamic typing: the settings check types themselves, so 20 is accepted where 20.0 goes and a
    # wrong type is one clear line instead of rclpy's exception
    d = ParameterDescriptor(description=text, read_only=m.get('read_only', True), dynamic_typing=True)
    if m.get('choices'):
        d.additional_constraints = 'one of: ' + ', '.join(map(str, m['choices']))
    elif m.get('lo') is not None and m.get('hi') is not None:
        if m['type'] == 'integer':
            d.integer_range = [IntegerRange(from_value=int(m['lo']), to_value=int(m['hi']), step=1)]
        elif m['type'] == 'double':
            d.floating_point_range = [FloatingPointRange(from_value=float(m['lo']), to_value=float(m['hi']))]
        else:
            d.additional_constraints = f'each value in [{m["lo"]}, {m["hi"]}]'
    return d


def declare_settings(node, cls, defaults=None, where=None, last=True, on_change=None):
    """Declare every field of ``cls`` (defaults from ``defaults`` or the dataclass) -> a validated instance.

    Raises SettingsError (one line) for a bad value, or (``last``: no more parameters follow) for an
    override that names no parameter of the node.  ``on_change``: see the module docstring (without
    it, a change of a writable field is validated and stored, and the node reads it when it wants).
    """
    obj = defaults if defaults is not None else cls()
    where = where or node.get_name()
    node._dkmpc_renamed = {**getattr(node, '_dkmpc_renamed', {}), **renamed(cls)}   # for refuse_unknown
    values = {}
    for leaf in leaves(cls):
        default = leaf.get(obj)
        try:
            node.declare_parameter(leaf.name, default, descriptor(leaf))
        except InvalidParameterValueException:
            # rclpy's own range check refused an override: the same words as every other bad value
            override = getattr(node, '_parameter_overrides', {}).get(leaf.name)
            try:
                check_value(leaf.name, leaf.meta, None if override is None else override.value)
            except SettingsError as e:
                raise SettingsError(f'{where}: {e}') from None
            raise
        try:
            values[leaf.name] = node.get_parameter(leaf.name).value
        except ParameterUninitializedException:
            values[leaf.name] = None
        if (values[leaf.name] is None and leaf.meta['type'].endswith('_array')
                and leaf.name in getattr(node, '_parameter_overrides', {})):
            # rcl cannot type an empty list (`x: []` in a parameter file, `-p x:=[]`): it arrives unset
            values[leaf.name] = []
    if last:              # a typo first: it explains a "required" or a default that did not change
        refuse_unknown(node)
    result = from_flat(cls, values, where, base=obj)
    _live_changes(node, cls, result, where, on_change)
    return result


def refuse_unknown(node, extra=(), renames=None):
    """SettingsError if an override (-p, --params-file) names no declared parameter of the node."""
    declared = set(node._parameters) | set(BUILTIN) | set(extra)
    unknown = set(getattr(node, '_parameter_overrides', {})) - declared
    if unknown:
        raise unknown_error(unknown, declared - set(BUILTIN), node.get_name(),
                            renames=renames if renames is not None else getattr(node, '_dkmpc_renamed', {}))


def refusal(cls, params, where):
    """Why a run-time change of ``params`` (rclpy Parameters) is refused, in the settings' words, or None.

    Parameters the settings do not hold (use_sim_time, another settings class's) are left to others."""
    by_name = {leaf.name: leaf for leaf in leaves(cls)}
    for p in params:
        leaf = by_name.get(p.name)
        if leaf is None:
            continue
        if leaf.meta.get('read_only', True):
            return f'{where}: {p.name} cannot change while the node runs: {fixed_reason(leaf)}'
        try:
            check_value(p.name, leaf.meta, p.value)
        except SettingsError as e:
            return f'{where}: {e}'
    return None


def _live_changes(node, cls, current, where, on_change):
    by_name = {leaf.name: leaf for leaf in leaves(cls)}
    state = {'settings': current}

    # rclpy applies the descriptors (read-only, range) before any callback: check first, in our words
    def guard(method, wrap_result):
        def checked(parameter_list):
            why = refusal(cls, parameter_list, where)
            if why is not None:
                return wrap_result(SetParametersResult(successful=False, reason=why), parameter_list)
            return method(parameter_list)
        return checked

    node.set_parameters = guard(node.set_parameters, lambda r, ps: [r] * len(ps))
    node.set_parameters_atomically = guard(node.set_parameters_atomically, lambda r, ps: r)

    def on_set(params):
        mine = {p.name: p.value for p in params if p.name in by_name}
        if not mine:
            return SetParametersResult(successful=True)
        why = refusal(cls, params, where)      # also here: a caller that went round the guard
        if why is not None:
            return SetParametersResult(successful=False, reason=why)
        try:
            new = from_flat(cls, mine, where, base=state['settings'])
            if on_change is not None:
                on_change(new, sorted(mine))
        except SettingsError as e:
            return SetParametersResult(successful=False, reason=str(e))
        except ValueError as e:                # what the node's build refused (a weight of the wrong length)
            return SetParametersResult(successful=False, reason=f'{where}: {e}')
        state['settings'] = new
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
