"""Declaring settings on a real rclpy node: overrides, unknown names, run-time changes; the node main."""
from dataclasses import dataclass

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from dkmpc_common.settings import SettingsError, param, section
from dkmpc_ros.node_main import help_text, run_node
from dkmpc_ros.params import declare_settings


@dataclass
class Inner:
    port: str = param(None, 'device path', type='string', required=True)


@dataclass
class Demo:
    RENAMED = {'steps': 'horizon'}
    horizon: int = param(10, 'steps', lo=1, hi=200, fixed='the QP has this many steps')
    rate_hz: float = param(50.0, 'rate', lo=1.0, hi=1000.0)
    limits: list = param([40.0], 'per channel', lo=0.0, hi=40.0)
    gain: float = param(0.1, 'changeable', lo=0.0, hi=1.0, read_only=False)
    inner: Inner = section(Inner)


def make(ctx, **overrides):
    node = Node('demo', context=ctx, parameter_overrides=[Parameter(k.replace('__', '.'), value=v)
                                                          for k, v in overrides.items()])
    return node, declare_settings(node, Demo)


@pytest.fixture
def ctx():
    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    rclpy.shutdown(context=c)


def test_overrides_typed_by_the_settings(ctx):
    node, s = make(ctx, horizon=20, rate_hz=20, limits=[30], inner__port='/dev/x')
    assert (s.horizon, s.rate_hz, s.limits, s.inner.port) == (20, 20.0, [30.0], '/dev/x')
    d = node.describe_parameter('rate_hz')
    assert d.read_only and d.floating_point_range[0].to_value == 1000.0 and d.description == 'rate'
    node.destroy_node()


@pytest.mark.parametrize('overrides, match', [
    (dict(horizn=20, inner__port='x'), r"demo: unknown parameter 'horizn' \(did you mean horizon\?\)"),
    (dict(limits=[400.0], inner__port='x'), r'limits = 400.0 is outside \[0.0, 40.0\]'),
    (dict(limits='abc', inner__port='x'), r'limits must be a list'),
    (dict(), r'inner.port is required: device path'),
])
def test_bad_overrides_are_one_clear_error(ctx, overrides, match):
    with pytest.raises(SettingsError, match=match):
        make(ctx, **overrides)


def test_run_time_changes_are_validated_and_read_only_ones_refused(ctx):
    node, _ = make(ctx, inner__port='x')
    assert node.set_parameters([Parameter('gain', value=0.5)])[0].successful
    bad = node.set_parameters([Parameter('gain', value=5.0)])[0]
    # the start's words, not rclpy's "Parameter gain out of range Min: ..."
    assert not bad.successful and bad.reason == 'demo: gain = 5.0 is outside [0.0, 1.0]'
    ro = node.set_parameters([Parameter('horizon', value=3)])[0]
    assert not ro.successful and ro.reason == 'demo: horizon cannot change while the node runs: the QP has this many steps'
    ro = node.set_parameters_atomically([Parameter('rate_hz', value=20.0)])
    assert not ro.successful and ro.reason == ('demo: rate_hz cannot change while the node runs: it is read once at '
                                               'start (restart the node with -p rate_hz:=VALUE)')
    assert node.get_parameter('horizon').value == 10 and node.get_parameter('gain').value == 0.5
    node.destroy_node()


def test_on_change_gets_the_new_settings_and_may_refuse(ctx):
    seen = []

    def on_change(new, names):
        if new.gain == 0.25:
            raise ValueError('gain 0.25 does not build')
        seen.append((new.gain, new.horizon, names))

    node = Node('demo', context=ctx, parameter_overrides=[Parameter('inner.port', value='x')])
    declare_settings(node, Demo, on_change=on_change)
    assert node.set_parameters([Parameter('gain', value=0.5)])[0].successful
    bad = node.set_parameters([Parameter('gain', value=0.25)])[0]
    assert not bad.successful and bad.reason == 'demo: gain 0.25 does not build'
    assert node.get_parameter('gain').value == 0.5 and seen == [(0.5, 10, ['gain'])]
    node.destroy_node()


def test_a_range_error_at_start_is_in_the_settings_words(ctx):
    with pytest.raises(SettingsError, match=r'^demo: rate_hz = 5000.0 is outside \[1.0, 1000.0\]$'):
        make(ctx, rate_hz=5000.0, inner__port='x')
    with pytest.raises(SettingsError, match=r'^demo: horizon = 500 is outside \[1, 200\]$'):
        make(ctx, horizon=500, inner__port='x')


def test_an_old_name_is_refused_naming_the_new_one(ctx):
    with pytest.raises(SettingsError, match=r"^demo: unknown parameter 'steps' \(renamed: it is horizon now\)$"):
        make(ctx, steps=20, inner__port='x')


def test_help_exits_0_before_rclpy_starts(capsys):
    made = []
    assert run_node('ros2 run pkg demo', lambda: made.append(1), [Demo], 'A demo node.', ['demo', '--help']) == 0
    out = capsys.readouterr().out
    assert not made and not rclpy.ok()
    assert out.startswith('usage: ros2 run pkg demo [-h]') and 'A demo node.' in out
    assert 'horizon (integer, default 10, range [1, 200]): steps' in out
    assert 'inner.port (string, required): device path' in out
    assert help_text('p', 'd', [Demo]).count('\n  ') == 5


def test_arguments_outside_ros_args_are_refused(capsys):
    made = []
    assert run_node('ros2 run pkg demo', lambda: made.append(1), [Demo], '', ['demo', 'horizon:=3']) == 2
    assert not made
    assert 'unexpected argument(s) horizon:=3: node parameters go after --ros-args' in capsys.readouterr().err


def test_a_construction_error_is_one_line_and_exit_2(capsys):
    def factory():
        raise SettingsError('demo: horizon = 0 is outside [1, 200]')
    assert run_node('ros2 run pkg demo', factory, [Demo], '', ['demo']) == 2
    assert capsys.readouterr().err == 'demo: horizon = 0 is outside [1, 200]\n'

    def factory2():
        raise FileNotFoundError('no such model: m.npz')
    assert run_node('ros2 run pkg demo', factory2, [Demo], '', ['demo']) == 2
    assert capsys.readouterr().err == 'demo: FileNotFoundError: no such model: m.npz\n'


def test_a_callback_caught_by_the_shutdown_is_a_clean_end_other_errors_are_not():
    class Node:
        def __init__(self, shut_down_first):
            self.context, self.shut_down_first, self.exited = rclpy.get_default_context(), shut_down_first, False

        def run(self):
            if self.shut_down_first:
                rclpy.shutdown()                 # what SIGTERM does under a running callback
            raise RuntimeError("Failed to publish: publisher's context is invalid")

        def on_exit(self):
            self.exited = True

        def destroy_node(self):
            pass

    made = []
    factory = lambda flag: (lambda: made.append(Node(flag)) or made[-1])
    assert run_node('ros2 run pkg demo', factory(True), [Demo], '', ['demo']) == 0
    assert made[-1].exited
    with pytest.raises(RuntimeError, match='context is invalid'):
        run_node('ros2 run pkg demo', factory(False), [Demo], '', ['demo'])
    assert made[-1].exited and not rclpy.ok()


def test_a_missing_params_file_is_one_line_and_exit_2(capsys, tmp_path):
    made = []
    argv = ['demo', '--ros-args', '--params-file', str(tmp_path / 'nope.yaml')]
    assert run_node('ros2 run pkg demo', lambda: made.append(1), [Demo], '', argv) == 2
    assert not made and capsys.readouterr().err == f'demo: parameter file {tmp_path / "nope.yaml"} not found\n'
    assert run_node('ros2 run pkg demo', lambda: made.append(1), [Demo], '',
                    ['demo', '--ros-args', '--params-file', 'config/nope.yaml']) == 2
    assert capsys.readouterr().err.startswith('demo: parameter file config/nope.yaml not found (relative to /')


# A node as its process's entry point (run_node with args None): its run() prints without a flush and
# returns 3, or leaves a worker thread that writes a file a moment later.
ENTRY_POINT = '''
import os, sys, threading, time
from pathlib import Path
from rclpy.node import Node
from dkmpc_ros.node_main import run_node

class Demo(Node):
    def __init__(self):
        super().__init__('demo_entry_point')

    def run(self):
        if os.environ['DEMO_CASE'] == 'thread':
            out = Path(os.environ['DEMO_FILE'])
            threading.Thread(target=lambda: (time.sleep(0.3), out.write_text('done'))).start()
        print('last words', end='')
        return 3

sys.argv = ['demo']
run_node('ros2 run pkg demo', Demo, [], '')
print('never here: run_node ended the process')
'''


@pytest.mark.parametrize('case', ['plain', 'thread'])
def test_as_the_entry_point_the_node_ends_its_process_with_its_code_and_output(case, tmp_path):
    """run_node ends the process without the interpreter's teardown (exit_process): the exit code and
    what was printed (through a buffered pipe) arrive; a worker thread still running is waited for."""
    import os
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items() if k != 'PYTHONUNBUFFERED'}
    env.update(DEMO_CASE=case, DEMO_FILE=str(tmp_path / 'thread.txt'))
    r = subprocess.run([sys.executable, '-c', ENTRY_POINT],
                       capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 3, r.stderr
    assert r.stdout == 'last words'
    assert (tmp_path / 'thread.txt').exists() == (case == 'thread')
