"""Declare a settings dataclass as a node's parameters and read it back, validated (ROS glue).

    self.settings = declare_settings(self, MpcSettings)      # -p horizon:=20, --params-file ...

Every field becomes one parameter with its description, unit, range or choices, and read-only
unless its metadata says read_only=False.  Values are typed by the settings (an integer where a
number goes is fine; a wrong type is one line naming the parameter), checked against their ranges,
and an override that names no declared parameter (a typo: -p horizn:=20) is refused, naming the
closest known name.  Changes at run time are validated the same way.
"""
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import ParameterUninitializedException

from .settings import SettingsError, check_value, from_flat, leaves, unknown_error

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


def declare_settings(node, cls, defaults=None, where=None, last=True):
    """Declare every field of ``cls`` (defaults from ``defaults`` or the dataclass) -> a validated instance.

    Raises SettingsError (one line) for a bad value, or (``last``: no more parameters follow) for an
    override that names no parameter of the node.
    """
    obj = defaults if defaults is not None else cls()
    values = {}
    for leaf in leaves(cls):
        default = leaf.get(obj)
        node.declare_parameter(leaf.name, default, descriptor(leaf))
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
    result = from_flat(cls, values, where or node.get_name(), base=obj)
    _validating_callback(node, cls)
    return result


def refuse_unknown(node, extra=()):
    """SettingsError if an override (-p, --params-file) names no declared parameter of the node."""
    declared = set(node._parameters) | set(BUILTIN) | set(extra)
    unknown = set(getattr(node, '_parameter_overrides', {})) - declared
    if unknown:
        raise unknown_error(unknown, declared - set(BUILTIN), node.get_name())


def _validating_callback(node, cls):
    by_name = {leaf.name: leaf for leaf in leaves(cls)}

    def check(params):
        for p in params:
            leaf = by_name.get(p.name)
            if leaf is None:
                continue
            try:
                check_value(p.name, leaf.meta, p.value)
            except SettingsError as e:
                return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
