"""Fixtures for every test in the workspace.

Every test session claims a free ROS_DOMAIN_ID (1..101) with a lock file and keeps DDS on
loopback, so two test runs on one machine never see each other and nothing leaves the host.
"""
import os

import pytest

import dkmpc_testing
from dkmpc_ros.processes import sigint_as_ctrl_c

# a run started in the background (`./dkmpc test &`, a CI runner) arrives with SIGINT ignored, and every
# child a test starts with subprocess would inherit that and shrug off the SIGINT that stops it
sigint_as_ctrl_c()
_claim = dkmpc_testing.claim_domain_id()
os.environ['ROS_DOMAIN_ID'] = str(_claim.domain_id)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)
for _name in ('ROS_STATIC_PEERS', 'FASTDDS_BUILTIN_TRANSPORTS'):   # a shell set up for two computers
    os.environ.pop(_name, None)
# The workspace's Fast DDS profile (the writers' 50 ms heartbeat, dkmpc_ros/qos.py), for the test
# process's own nodes as for the children (dkmpc_ros.processes.loopback_env).
_profiles = os.path.join(os.path.dirname(__file__), 'src', 'dkmpc_ros', 'config', 'fastdds.xml')
if os.path.isfile(_profiles):
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = _profiles


@pytest.fixture
def ros_node(request):
    """An rclpy node in its own context; spin it with dkmpc_testing.spin_until."""
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('test_' + request.node.name.replace('[', '_').replace(']', '_')
                             .replace('-', '_')[:40], context=ctx)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.fixture
def launch(tmp_path):
    """Start installed executables (as `ros2 run` would) or scripts; all are stopped at teardown.

    launch('chordata_sim', 'sim', '--ros-args', '-p', 'seed:=1') -> dkmpc_testing.Process

    DKMPC_TEST_PLANT=rod (environment) starts every sim launched here with -p plant:=rod, unless
    the test names a plant itself: the graph tests judged on the Cosserat-rod plant.
    """
    procs = []
    plant = os.environ.get('DKMPC_TEST_PLANT')   # e.g. rod: every graph test's sim on that plant

    def start(pkg, exe, *args, **kw):
        args = list(args)
        if plant and (pkg, exe) == ('chordata_sim', 'sim') and not any(a.startswith('plant:=') for a in args):
            args += ['-p', f'plant:={plant}'] if '--ros-args' in args else ['--ros-args', '-p', f'plant:={plant}']
        p = dkmpc_testing.Process.start_executable(pkg, exe, args, log_dir=tmp_path, **kw)
        procs.append(p)
        return p

    yield start
    for p in reversed(procs):
        p.stop()


NEEDS_A_TRAINED_MODEL = ('small_bag', 'small_models')


def pytest_collection_modifyitems(items):
    """A test that needs the small bag or model is slow (pytest.ini): built from nothing they take
    about 40 s, so `./dkmpc test --fast` leaves such tests out rather than build them."""
    for item in items:
        if any(name in getattr(item, 'fixturenames', ()) for name in NEEDS_A_TRAINED_MODEL):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope='session')
def small_bag():
    """A small simulator dataset: 8,000 tuples from `collect_sim` (seed 3; tip, pressure commands and
    pressure states, about 5 s); the path of the bag (dkmpc_testing.small_bag: built once per digest of
    its sources and kept in runs/cache/test-fixtures/)."""
    return dkmpc_testing.small_bag()


@pytest.fixture(scope='session')
def small_models():
    """The small simulator dataset (`small_bag`) and a deep (DK-MPC) model trained on it, 20 epochs of
    the default schedule (about 25 s on one core; dkmpc_testing.small_models, kept like the bag).  Shared
    by every test that needs a real model.  Returns a dict of paths: bag, deep."""
    return dkmpc_testing.small_models()
