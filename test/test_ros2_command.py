"""The workspace's minimal `ros2` command and the `./dkmpc env` shell setup."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROS2 = ROOT / 'tools' / 'bin' / 'ros2'


@pytest.fixture
def fake_prefix(tmp_path):
    """An ament prefix holding package 'fakepkg' with executable 'echo_args' (prints its argv)."""
    (tmp_path / 'share/ament_index/resource_index/packages').mkdir(parents=True)
    (tmp_path / 'share/ament_index/resource_index/packages/fakepkg').write_text('')
    lib = tmp_path / 'lib/fakepkg'
    lib.mkdir(parents=True)
    exe = lib / 'echo_args'
    exe.write_text(f'#!{sys.executable}\nimport sys, json\nprint(json.dumps(sys.argv[1:]))\n')
    exe.chmod(0o755)
    (lib / 'not_executable.txt').write_text('data')
    return tmp_path


def ros2(*args, prefix=None, buffered=False):
    env = os.environ.copy()
    if buffered:                    # as in a shell without PYTHONUNBUFFERED: the output waits in buffers
        env.pop('PYTHONUNBUFFERED', None)
    if prefix is not None:
        env['AMENT_PREFIX_PATH'] = f'{prefix}:{env.get("AMENT_PREFIX_PATH", "")}'
    return subprocess.run([sys.executable, str(ROS2), *args], capture_output=True, text=True, env=env, timeout=30)


def test_run_passes_all_arguments(fake_prefix):
    r = ros2('run', 'fakepkg', 'echo_args', 'a', '--flag', '--ros-args', '-p', 'x:=1', '-r', '__node:=n',
             prefix=fake_prefix)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == '["a", "--flag", "--ros-args", "-p", "x:=1", "-r", "__node:=n"]'


def test_run_unknown_package_fails_clearly(fake_prefix):
    r = ros2('run', 'no_such_pkg', 'x', prefix=fake_prefix)
    assert r.returncode != 0
    assert "Package 'no_such_pkg' not found" in r.stderr


def test_run_unknown_executable_lists_what_exists(fake_prefix):
    r = ros2('run', 'fakepkg', 'nope', prefix=fake_prefix)
    assert r.returncode != 0
    assert "No executable found: 'nope'" in r.stderr and 'echo_args' in r.stderr
    assert 'not_executable.txt' not in r.stderr


def test_pkg_executables(fake_prefix):
    r = ros2('pkg', 'executables', 'fakepkg', prefix=fake_prefix)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ['fakepkg echo_args']
    r = ros2('pkg', 'executables', prefix=fake_prefix)
    assert 'fakepkg echo_args' in r.stdout.splitlines()


@pytest.mark.parametrize('verb', [['bag', 'record'], ['pkg', 'list'], ['doctor'], ['action', 'list']])
def test_other_verbs_say_they_need_full_ros(verb):
    r = ros2(*verb)
    assert r.returncode != 0
    assert 'needs a full ROS 2 Jazzy install' in r.stderr


def test_a_verb_ends_with_its_exit_code_and_all_its_output_through_a_pipe():
    """The verbs exit without the interpreter's teardown (tools/bin/ros2: exit_now): what they printed
    still arrives whole through a pipe, and a refusal keeps its message and exit code."""
    r = ros2('interface', 'show', 'dkmpc_msgs/msg/ControllerStatus', buffered=True)
    assert r.returncode == 0, r.stderr
    fields = [line for line in (ROOT / 'src/dkmpc_msgs/msg/ControllerStatus.msg').read_text().splitlines()
              if line and not line.startswith('#')]
    shown = [line for line in r.stdout.splitlines() if line and not line.startswith(('#', '\t'))]
    assert shown == fields                      # every field, the last one included
    r = ros2('interface', 'show', 'dkmpc_msgs/msg/NoSuchMessage', buffered=True)
    assert r.returncode == 1 and 'NoSuchMessage' in r.stderr and not r.stdout
    r = ros2('interface', 'show', '--no-such-option', 'std_msgs/msg/String')
    assert r.returncode == 2 and 'unrecognized arguments' in r.stderr    # argparse's own exit code


def test_help_lists_every_verb_it_has():
    r = ros2('--help')
    assert r.returncode == 0
    for verb in ('run', 'pkg executables', 'launch', 'topic list|echo|hz|info|pub', 'node list|info',
                 'param list|get|set|dump', 'service list|type|call', 'interface show', 'lifecycle nodes|get|set',
                 'bag info'):
        assert f'ros2 {verb}' in r.stdout, verb


def test_dkmpc_env_sets_up_a_shell():
    """eval "$(./dkmpc env)" gives the venv, the built packages, loopback DDS and a ros2 command."""
    script = ('eval "$(./dkmpc env)" && echo "range=$ROS_AUTOMATIC_DISCOVERY_RANGE" && '
              'echo "domain=$ROS_DOMAIN_ID" && python -c "import dkmpc_msgs.msg, rclpy; print(\'imports ok\')" && '
              'command -v ros2 && ros2 pkg executables dkmpc_msgs; echo "rc=$?"')
    env = {k: v for k, v in os.environ.items() if not k.startswith(('AMENT', 'ROS_', 'COLCON', 'VIRTUAL_ENV'))}
    env['PATH'] = '/usr/local/bin:/usr/bin:/bin'
    r = subprocess.run(['bash', '-c', script], cwd=ROOT, capture_output=True, text=True, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert 'range=LOCALHOST' in lines
    domain = int(next(ln for ln in lines if ln.startswith('domain='))[7:])
    assert 1 <= domain <= 101
    assert 'imports ok' in lines
    assert lines[-1] == 'rc=0'


def test_demo_help_needs_no_setup_or_build(tmp_path):
    """`./dkmpc demo --help` prints the options at once, even in a copy without a venv or a build."""
    import shutil
    for name in ('dkmpc', 'requirements.txt'):
        shutil.copy2(ROOT / name, tmp_path / name)
    shutil.copytree(ROOT / 'tools', tmp_path / 'tools')
    r = subprocess.run([str(tmp_path / 'dkmpc'), 'demo', '--help'], capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, DKMPC_PYTHON=sys.executable))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith('usage: ./dkmpc demo') and '--fresh' in r.stdout
    assert 'setup' not in r.stderr and not (tmp_path / '.venv').exists() and not (tmp_path / 'install').exists()


def test_the_readmes_bags_and_models_folders_are_ignored():
    r = subprocess.run(['git', 'check-ignore', 'bags/run1/metadata.yaml', 'models/dkmpc.npz'], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.stdout.split() == ['bags/run1/metadata.yaml', 'models/dkmpc.npz'], r.stderr
