"""Fixtures for every test in the workspace.

Every test session claims a free ROS_DOMAIN_ID (1..101) with a lock file and keeps DDS on
loopback, so two test runs on one machine never see each other and nothing leaves the host.
"""
import os

import pytest

import dkmpc_testing

_claim = dkmpc_testing.claim_domain_id()
os.environ['ROS_DOMAIN_ID'] = str(_claim.domain_id)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)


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
    """
    procs = []

    def start(pkg, exe, *args, **kw):
        p = dkmpc_testing.Process.start_executable(pkg, exe, list(args), log_dir=tmp_path, **kw)
        procs.append(p)
        return p

    yield start
    for p in reversed(procs):
        p.stop()
