"""ros2 launch of the shipped launch files, for real: the workspace's ros2 command starts the installed
executables, and this test reads the graph they bring up over DDS (loopback), then stops it with Ctrl-C."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import dkmpc_testing
from dkmpc_common import topics

pytestmark = pytest.mark.graph
ROOT = Path(__file__).resolve().parents[1]
ROS2 = ROOT / 'tools' / 'bin' / 'ros2'


class Launched:
    def __init__(self, tmp_path, *args):
        self.log = tmp_path / f'launch-{time.monotonic_ns()}.log'
        self._f = open(self.log, 'w')
        self.p = subprocess.Popen([sys.executable, str(ROS2), 'launch', *map(str, args)], stdout=self._f,
                                  stderr=subprocess.STDOUT, cwd=tmp_path, start_new_session=True)

    def output(self):
        return self.log.read_text()

    def stop(self, timeout=60):
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGINT)          # the terminal's Ctrl-C
        rc = self.p.wait(timeout=timeout)
        self._f.close()
        return rc


@pytest.fixture
def ros2_launch(tmp_path):
    started = []

    def start(*args):
        started.append(Launched(tmp_path, *args))
        return started[-1]
    yield start
    for s in started:
        s.stop()


def nodes(node):
    return {ns.rstrip('/') + '/' + n for n, ns in node.get_node_names_and_namespaces()}


def test_sim_launch_brings_up_the_graph_and_the_mpc_commands(ros_node, ros2_launch, small_models):
    from dkmpc_msgs.msg import PressureCommand
    from dkmpc_ros import qos
    cmds = []
    ros_node.create_subscription(PressureCommand, topics.resolved(topics.PRESSURE_CMD), cmds.append, qos.STREAM_IN)
    launch = ros2_launch('dkmpc_controller', 'sim.launch.yaml', f'model:={small_models["deep"]}', 'trajectory:=T')
    want = {'/chordata_sim', '/encoder', '/mpc', '/reference'}
    assert dkmpc_testing.spin_until(ros_node, lambda: want <= nodes(ros_node) and len(cmds) >= 20, 90), \
        launch.output()
    in_graph = dict(ros_node.get_topic_names_and_types())
    for t in (topics.resolved(topics.TIP), topics.resolved(topics.PRESSURE_STATE), topics.resolved(topics.REFERENCE), topics.resolved(topics.STATUS), topics.resolved(topics.MODEL_INFO)):
        assert t in in_graph, in_graph
    assert all(len(c.pressures_kpa) == 9 for c in cmds)
    assert launch.stop() == 0
    out = launch.output()
    for label in ('sim-1', 'encoder-2', 'mpc-3', 'reference-4'):
        assert f'[INFO] [{label}]: process has finished cleanly' in out, out
    stops = [out.index(f"sending signal 'SIGINT' to process[{label}]") for label in ('reference-4', 'mpc-3', 'sim-1')]
    assert stops == sorted(stops)                          # the last started first
    assert '[mpc-3] ' in out and "trajectory 'T'" in out   # each process's lines, prefixed


def test_sim_launch_namespace_moves_the_nodes(ros_node, ros2_launch, small_models):
    launch = ros2_launch('dkmpc_controller', 'sim.launch.yaml', f'model:={small_models["deep"]}', 'namespace:=arm2')
    want = {'/arm2/chordata_sim', '/arm2/encoder', '/arm2/mpc', '/arm2/reference'}
    assert dkmpc_testing.spin_until(ros_node, lambda: want <= nodes(ros_node), 90), launch.output()
    assert not {'/mpc', '/chordata_sim'} & nodes(ros_node)
    assert launch.stop() == 0


def test_control_launch_drives_a_separately_started_sim(ros_node, ros2_launch, launch, small_models, tmp_path):
    from dkmpc_msgs.msg import PressureCommand
    from dkmpc_ros import qos
    launch('chordata_sim', 'sim')                             # the robot PC's half
    cmds = []
    ros_node.create_subscription(PressureCommand, topics.resolved(topics.PRESSURE_CMD), cmds.append, qos.STREAM_IN)
    ctl = ros2_launch('dkmpc_controller', 'control.launch.yaml', f'model:={small_models["deep"]}', 'record:=true',
                      f'bag:={tmp_path / "bag"}')
    want = {'/encoder', '/mpc', '/reference', '/dkmpc_record', '/chordata_sim'}
    assert dkmpc_testing.spin_until(ros_node, lambda: want <= nodes(ros_node) and len(cmds) >= 10, 90), ctl.output()
    assert ctl.stop() == 0
    assert (tmp_path / 'bag' / 'metadata.yaml').is_file(), ctl.output()     # the recorder closed its bag


def test_record_launch_excites_records_and_ends_by_itself(ros_node, launch, tmp_path):
    launch('chordata_sim', 'sim')
    bag = tmp_path / 'run1'
    r = subprocess.run([sys.executable, str(ROS2), 'launch', 'dkmpc_model', 'record.launch.yaml', f'bag:={bag}',
                        'duration_s:=3.0', 'seed:=3'], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'excite-2 ended (on_exit: shutdown)' in r.stdout
    assert '[INFO] [record-1]: process has finished cleanly' in r.stdout
    import yaml
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count'] for t in meta['topics_with_message_count']}
    assert counts.get(topics.resolved(topics.PRESSURE_CMD), 0) >= 20 and counts.get(topics.resolved(topics.TIP), 0) >= 20, counts  # 60 sent
