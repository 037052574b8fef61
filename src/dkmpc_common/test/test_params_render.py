"""A defaults file written from settings dataclasses: every field, its comment, values that read back."""
from dataclasses import dataclass

import pytest
import yaml

from dkmpc_common.params_files import read_params_file, render_params_file, yaml_value
from dkmpc_common.settings import param, section, to_flat


@dataclass
class Serial:
    """The serial link."""
    port: str = param(None, 'serial device', type='string', required=('serial',))
    baudrate: int = param(115200, 'baud rate', lo=1200, hi=10_000_000)


@dataclass
class Empty:
    path: str = param(None, 'a file', type='string', required=True)


@dataclass
class Demo:
    backend: str = param(None, 'device', type='string', choices=('serial', 'null'), required=True)
    rate_hz: float = param(50.0, 'write rate', lo=1.0, hi=1000.0, unit='Hz')
    tol: float = param(1e-05, 'a small number')
    word: str = param('yes', 'a string YAML 1.1 would read as true')
    blank: str = param('', 'an empty string')
    names: list = param(['a', 'off'], 'strings')
    serial: Serial = section(Serial)
    empty: Empty = section(Empty)


def test_every_field_is_written_with_its_comment_and_reads_back_as_the_default(tmp_path):
    text = render_params_file([Demo()], header='Parameters of demo.\n\nSecond paragraph.')
    assert text.startswith('# Parameters of demo.\n#\n# Second paragraph.\n/**:\n  ros__parameters:\n')
    assert '    # backend: (required, no default) device\n' in text
    assert '    # write rate [Hz]\n    rate_hz: 50.0\n' in text
    assert '    # The serial link.\n    serial:\n      # port: (required for backend serial, no default)' in text
    assert '    # empty:\n      # path: (required, no default) a file\n' in text     # no value: no null section
    path = tmp_path / 'demo.yaml'
    path.write_text(text)
    commented = render_params_file([Demo()], commented=['serial.baudrate'])
    assert '      # baudrate: 115200    (the default; not set by this file)\n' in commented
    want = {k: v for k, v in to_flat(Demo()).items() if v is not None}
    assert read_params_file(path, 'demo') == want
    assert read_params_file(path, 'other') == want          # '/**': any node, any namespace


@pytest.mark.parametrize('value', [0.0001, 1e-05, 2.5e10, float('inf'), -float('inf'), 3, True, 'O', 'on', 'no',
                                   '', '127.0.0.1', 'a: b', '#x', [0.0, 1e-07], ['yes', 'x'], []])
def test_values_read_back_with_their_type(value):
    back = yaml.safe_load(f'k: {yaml_value(value)}')['k']
    assert back == value and type(back) is type(value)
