"""Settings dataclasses: types, ranges, choices, lengths, required values, unknown names, files, help."""
from dataclasses import dataclass

import pytest

from dkmpc_common.params_files import from_params_files, read_params_file
from dkmpc_common.settings import SettingsError, from_flat, leaves, names, param, section, to_flat, validate
from dkmpc_common.settings_help import help_lines


@dataclass
class Serial:
    port: str = param(None, 'serial device', type='string', required=('serial',))
    baudrate: int = param(115200, 'baud rate', lo=1200, hi=10_000_000)


@dataclass
class Demo:
    backend: str = param(None, 'device', type='string', choices=('serial', 'null'), required=True)
    rate_hz: float = param(50.0, 'write rate', lo=1.0, hi=1000.0, unit='Hz')
    horizon: int = param(10, 'steps', lo=1, hi=200)
    vent: bool = param(True, 'vent at exit')
    max_kpa: list = param([40.0], 'per channel', lo=0.0, hi=40.0, unit='kPa')
    xyz: list = param([0.0, 0.0, 0.0], 'a point', length=3)
    gain: float = param(0.1, 'changeable', lo=0.0, hi=1.0, read_only=False)
    serial: Serial = section(Serial)


def test_leaves_flatten_sections_in_field_order():
    assert names(Demo) == ['backend', 'rate_hz', 'horizon', 'vent', 'max_kpa', 'xyz', 'gain', 'serial.port',
                           'serial.baudrate']
    kinds = {leaf.name: leaf.type for leaf in leaves(Demo)}
    assert kinds == {'backend': 'string', 'rate_hz': 'double', 'horizon': 'integer', 'vent': 'bool',
                     'max_kpa': 'double_array', 'xyz': 'double_array', 'gain': 'double',
                     'serial.port': 'string', 'serial.baudrate': 'integer'}


def test_a_parameter_type_that_ros_does_not_have_is_refused_where_the_field_is_written():
    with pytest.raises(TypeError, match="type='float' is none of bool, integer, double"):
        param(None, 'a typo of double', type='float')


def test_values_are_coerced_to_their_type():
    s = from_flat(Demo, {'backend': 'null', 'rate_hz': 20, 'horizon': 20.0, 'max_kpa': 30, 'xyz': [0, 1, 2]})
    assert s.rate_hz == 20.0 and isinstance(s.rate_hz, float)
    assert s.horizon == 20 and isinstance(s.horizon, int)
    assert s.max_kpa == [30.0]                      # one number: one value for every channel
    assert s.xyz == [0.0, 1.0, 2.0] and all(isinstance(v, float) for v in s.xyz)
    assert to_flat(s)['serial.baudrate'] == 115200


@pytest.mark.parametrize('values, match', [
    ({'rate_hz': 'fast'}, r'rate_hz must be a number, got .fast.'),
    ({'horizon': 20.5}, r'horizon must be an integer, got 20.5'),
    ({'vent': 1}, r'vent must be true or false, got 1'),
    ({'backend': 3}, r'backend must be a string, got 3'),
    ({'max_kpa': ['a']}, r'max_kpa must be a list of numbers'),
    ({'rate_hz': 0.5}, r'rate_hz = 0.5 is outside \[1.0, 1000.0\] Hz'),
    ({'max_kpa': [20.0, 400.0]}, r'max_kpa = 400.0 is outside \[0.0, 40.0\] kPa'),
    ({'rate_hz': float('nan')}, r'rate_hz = nan is outside'),
    ({'xyz': [1.0, 2.0]}, r'xyz needs 3 values, got 2'),
    ({'backend': 'seriel'}, r"backend = 'seriel': choose one of serial, null \(did you mean serial\?\)"),
])
def test_bad_values_are_named(values, match):
    with pytest.raises(SettingsError, match=match):
        from_flat(Demo, dict({'backend': 'null'}, **values), where='demo')


def test_every_problem_is_listed_in_one_line():
    with pytest.raises(SettingsError) as e:
        from_flat(Demo, {'rate_hz': 0.0, 'horizon': 0}, where='demo')
    text = str(e.value)
    assert '\n' not in text and text.startswith('demo: ')
    assert 'rate_hz = 0.0' in text and 'horizon = 0' in text and 'backend is required: device' in text


def test_required_for_a_backend():
    with pytest.raises(SettingsError, match=r'serial.port is required \(backend serial\): serial device'):
        from_flat(Demo, {'backend': 'serial'})
    assert from_flat(Demo, {'backend': 'serial', 'serial.port': '/dev/x'}).serial.port == '/dev/x'
    assert from_flat(Demo, {'backend': 'null'}).serial.port is None


def test_unknown_names_are_refused_with_the_closest_known_one():
    with pytest.raises(SettingsError, match=r"demo: unknown parameter 'horizn' \(did you mean horizon\?\)"):
        from_flat(Demo, {'backend': 'null', 'horizn': 20}, where='demo')
    with pytest.raises(SettingsError, match=r"unknown parameters 'serial.baud' \(did you mean serial.baudrate\?\), "
                                            r"'zzz'$"):
        from_flat(Demo, {'backend': 'null', 'serial.baud': 9600, 'zzz': 1}, where='demo')


def test_validate_checks_an_instance_built_in_code():
    s = Demo(backend='null', horizon=0)
    with pytest.raises(SettingsError, match='horizon = 0 is outside'):
        validate(s)
    assert validate(Demo(backend='null', rate_hz=5)).rate_hz == 5.0


def test_parameter_files_layer_like_the_node(tmp_path):
    a = tmp_path / 'a.yaml'
    a.write_text('/**:\n  ros__parameters:\n    rate_hz: 10.0\n    serial:\n      baudrate: 9600\n'
                 'other:\n  ros__parameters:\n    horizon: 99\n')
    b = tmp_path / 'b.yaml'
    b.write_text('demo:\n  ros__parameters:\n    rate_hz: 30.0\n    backend: "null"\n')
    assert read_params_file(a, 'demo') == {'rate_hz': 10.0, 'serial.baudrate': 9600}
    s = from_params_files(Demo, [a, b], 'demo', {'horizon': 5})
    assert (s.rate_hz, s.serial.baudrate, s.horizon, s.backend) == (30.0, 9600, 5, 'null')
    with pytest.raises(SettingsError, match=r"b.yaml: no parameters for node 'other'"):
        read_params_file(b, 'other')
    with pytest.raises(SettingsError, match='cannot read parameter file'):
        read_params_file(tmp_path / 'missing.yaml', 'demo')


def test_help_lines_say_type_default_range_and_meaning():
    lines = help_lines(Demo)
    assert lines[0] == 'backend (string, required, one of serial | null): device'
    assert 'rate_hz (double, default 50.0, range [1.0, 1000.0], Hz): write rate' in lines
    assert 'serial.port (string, required for backend serial): serial device' in lines
    assert 'gain (double, default 0.1, range [0.0, 1.0], changeable at run time): changeable' in lines
