"""Declare one of settings.py's parameter sets on a node and read it back (ROS glue)."""
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter

TYPES = {'string': Parameter.Type.STRING, 'double_array': Parameter.Type.DOUBLE_ARRAY,
         'integer': Parameter.Type.INTEGER, 'double': Parameter.Type.DOUBLE}


def declare(node, specs):
    """Declare every parameter (descriptions, ranges); a None default is declared without a value."""
    for name, s in specs.items():
        d = ParameterDescriptor(description=s.description)
        if isinstance(s.range, tuple) and s.range and isinstance(s.range[0], str):
            d.additional_constraints = 'one of: ' + ', '.join(s.range)
        elif s.range is not None and isinstance(s.default, bool) is False:
            if isinstance(s.default, int):
                d.integer_range = [IntegerRange(from_value=int(s.range[0]), to_value=int(s.range[1]), step=1)]
            elif isinstance(s.default, float):
                d.floating_point_range = [FloatingPointRange(from_value=float(s.range[0]),
                                                             to_value=float(s.range[1]))]
        if s.default is None:
            node.declare_parameter(name, TYPES[s.type], d)
        else:
            node.declare_parameter(name, s.default, d)


def values(node, specs):
    """name -> value (None where no value was given)."""
    out = {}
    for name in specs:
        try:
            v = node.get_parameter(name).value
        except ParameterUninitializedException:
            v = None
        out[name] = list(v) if hasattr(v, 'tolist') or isinstance(v, (list, tuple)) else v
    return out
