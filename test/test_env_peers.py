"""`./dkmpc env --peers`: the shell a two-computer set-up gets is the one the two-host tests run with."""
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NAMES = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS', 'FASTDDS_BUILTIN_TRANSPORTS',
         'FASTRTPS_DEFAULT_PROFILES_FILE', 'ROS_DOMAIN_ID')


def shell_env(*args, env=None):
    """The variables after eval "$(./dkmpc env ARGS)" in a fresh bash (None: unset); rc and stderr."""
    script = f'eval "$({ROOT}/dkmpc env {" ".join(args)})" || exit 9; ' + \
        '; '.join(f'echo "{n}=${{{n}-<unset>}}"' for n in NAMES)
    r = subprocess.run(['bash', '-c', script], capture_output=True, text=True, timeout=60,
                       env={**os.environ, **(env or {})})
    values = dict(line.split('=', 1) for line in r.stdout.splitlines() if '=' in line)
    return {n: (None if values.get(n) == '<unset>' else values.get(n)) for n in NAMES}, r


def test_peers_give_the_harness_environment():
    from dkmpc_ros.processes import peer_env
    got, r = shell_env('--peers', '10.203.0.2,10.203.0.3', '--domain', '17')
    assert r.returncode == 0, r.stderr
    want = peer_env(['10.203.0.2', '10.203.0.3'], 17)
    assert got == {n: want.get(n) for n in NAMES}, (got, r.stderr)
    assert got['ROS_STATIC_PEERS'] == '10.203.0.2;10.203.0.3' and got['FASTDDS_BUILTIN_TRANSPORTS'] == 'UDPv4'
    assert Path(got['FASTRTPS_DEFAULT_PROFILES_FILE']).is_file()


def test_without_peers_the_loopback_default_stays_and_a_set_up_for_peers_is_undone():
    got, r = shell_env(env={'ROS_STATIC_PEERS': '10.203.0.9', 'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'})
    assert r.returncode == 0, r.stderr
    assert got['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert got['ROS_STATIC_PEERS'] is None and got['FASTDDS_BUILTIN_TRANSPORTS'] is None


@pytest.mark.parametrize('args, words', [
    (('--peers', "'10.0.0.1;rm -rf x'"), 'is not an address or host name'),
    (('--peers', '10.203.0.2'), 'give --domain N'),           # the checkouts' default domains differ
    (('--peers', '10.203.0.2', '--domain', '999'), '--domain must be a number 0..232'),
    (('--peer', '10.203.0.2'), "unknown argument '--peer'"),
])
def test_mistakes_are_one_line_and_nothing_is_set(args, words):
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    r = subprocess.run(['bash', '-c', f'{ROOT}/dkmpc env {" ".join(args)}'], capture_output=True, text=True,
                       timeout=60, env=env)
    assert r.returncode != 0 and r.stdout == '' and words in r.stderr, (r.stdout, r.stderr)


def test_the_fastdds_profile_loads_without_errors(tmp_path):
    """A node started with config/fastdds.xml: Fast DDS reports no XML error (it would, and fall back
    to the 3 s heartbeat, for a malformed profile)."""
    from dkmpc_ros.processes import fastdds_profiles_file, loopback_env
    env = loopback_env()
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == fastdds_profiles_file()
    code = ('import rclpy; rclpy.init(); n = rclpy.create_node("profile_check"); '
            'from std_msgs.msg import String; n.create_publisher(String, "/x", 10); n.destroy_node(); rclpy.shutdown()')
    r = subprocess.run(['python', '-c', code], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0 and 'XMLPARSER' not in r.stderr + r.stdout and 'Error' not in r.stderr, r.stderr
