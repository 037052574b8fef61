"""An empty list in a parameter file (`streaming_mode: []` in the shipped tracker.yaml) or `-p x:=[]`:
rcl cannot type it and hands it over unset; declare_settings reads it as the empty list it is."""
from dataclasses import dataclass

import rclpy

from dkmpc_common.settings import param
from dkmpc_ros.params import declare_settings


@dataclass
class WithLists:
    modes: list = param([1, 2], 'integers', type='integer_array')
    names: list = param(['a'], 'strings', type='string_array')
    gains: list = param([0.5], 'numbers')


def declared(tmp_path, *args):
    f = tmp_path / 'p.yaml'
    f.write_text('lists:\n  ros__parameters:\n    modes: []\n')
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('lists', context=ctx, cli_args=['--ros-args', '--params-file', str(f), *args])
        try:
            return declare_settings(node, WithLists)
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_an_empty_list_in_a_parameter_file_or_on_the_command_line_is_empty(tmp_path):
    s = declared(tmp_path)
    assert (s.modes, s.names, s.gains) == ([], ['a'], [0.5])
    s = declared(tmp_path, '-p', 'names:=[]', '-p', 'gains:=[]')
    assert (s.modes, s.names, s.gains) == ([], [], [])
