"""Live tuning over DDS: a weight set on the running mpc (the SetParameters service, what
`ros2 param set /mpc q "[300.0]"` calls) changes the cost its status reports from the next tick, and
no command is missed; what may not change is refused, saying why, in the start's words."""
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy

import dkmpc_testing
from dkmpc_common import topics
from dkmpc_testing import write_rbf_artifact

RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
DT = 0.05


def call(node, future, timeout=15.0):
    assert dkmpc_testing.spin_until(node, future.done, timeout), 'no answer from the parameter service'
    return future.result()


@pytest.mark.graph
def test_a_weight_set_while_running_is_in_use_at_the_next_tick_and_no_command_is_missed(ros_node, launch, tmp_path):
    from dkmpc_msgs.msg import ControllerStatus, PressureCommand
    write_rbf_artifact(tmp_path / 'm.npz')
    status, cmds = [], []
    stamp = lambda m: m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
    ros_node.create_subscription(ControllerStatus, topics.STATUS, status.append, RELIABLE)
    stamp_ns = lambda m: m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
    ros_node.create_subscription(PressureCommand, topics.PRESSURE_CMD, lambda m: cmds.append(stamp_ns(m)), RELIABLE)
    launch('chordata_sim', 'sim')
    launch('dkmpc_controller', 'reference', '--ros-args', '-p', 'trajectory:=circle', '-p', 'start_delay_s:=0.5',
           '-p', 'repeat:=true')
    mpc = launch('dkmpc_controller', 'mpc', '--ros-args', '-p', f'model:={tmp_path / "m.npz"}',
                 '-p', 'encoder_check_timeout_s:=0.0', '-p', 'hold_timeout_s:=600.0')
    solved = lambda: [m for m in status if m.qp_status.startswith('solved')]
    assert dkmpc_testing.spin_until(ros_node, lambda: len(solved()) >= 40, 90), mpc.output()[-3000:]

    client = AsyncParameterClient(ros_node, 'mpc')
    assert client.wait_for_services(timeout_sec=20.0)
    sent = ros_node.get_clock().now().nanoseconds * 1e-9
    result = call(ros_node, client.set_parameters([Parameter('q', value=[300.0])])).results[0]
    answered = ros_node.get_clock().now().nanoseconds * 1e-9
    assert result.successful, result.reason
    assert dkmpc_testing.spin_until(ros_node, lambda: status and stamp(status[-1]) > answered + 1.5, 10)

    retuned = [m for m in status if 'retuned: q' in m.qp_status]
    assert len(retuned) == 1, [m.qp_status for m in status[-60:]]
    t_swap = stamp(retuned[0])
    # within one tick of the answer (the stamps are the same machine's clock)
    assert sent <= t_swap <= answered + DT + 0.01, (sent, t_swap, answered)
    before = [m.cost for m in status if t_swap - 1.0 <= stamp(m) < t_swap and m.qp_status.startswith('solved')]
    after = [m.cost for m in status if t_swap <= stamp(m) < t_swap + 1.0 and m.qp_status.startswith('solved')]
    ratio = np.median(after) / np.median(before)
    print(f'\ncost median over 1 s: {np.median(before):.4g} before, {np.median(after):.4g} after q 100 -> 300 '
          f'(x{ratio:.2f}); swap {1e3 * (t_swap - answered):+.1f} ms after the answer')
    assert ratio > 1.5, (before, after)
    # every tick around the change sent its command (the status and the command share the tick's stamp)
    window = [m for m in status if t_swap - 1.0 <= stamp(m) < t_swap + 1.0]
    sent_cmds = set(cmds)
    missing = [m.qp_status for m in window if stamp_ns(m) not in sent_cmds]
    n_before = sum(1 for m in window if stamp(m) < t_swap)
    n_after = len(window) - n_before
    print(f'ticks in the second before / after: {n_before} / {n_after}, commands missing: {len(missing)}')
    assert not missing and abs(n_before - n_after) <= 2, (missing, n_before, n_after)

    # refused, saying why, in the words of the start; nothing changes
    for p, reason in [
            (Parameter('horizon', value=20), "mpc: horizon cannot change while the node runs: the QP's size is "
                                             'fixed at start'),
            (Parameter('u_max_kpa', value=45.0), 'mpc: u_max_kpa cannot change while the node runs: a pressure '
                                                 'bound protects the arm: change it with a restart, deliberately'),
            (Parameter('q', value=[-1.0]), 'mpc: q = -1.0 is outside [0.0, inf]'),
            (Parameter('integral_gain', value=2.0), 'mpc: integral_gain = 2.0 is outside [0.0, 1.0]'),
            (Parameter('q', value=[1.0, 2.0]), 'mpc: q (cost tip: one value or n_tip values): expected a scalar '
                                               'or 3 values, got shape (2,)')]:
        r = call(ros_node, client.set_parameters([p])).results[0]
        assert not r.successful and r.reason == reason, (p.name, r.reason)
    values = call(ros_node, client.get_parameters(['q', 'horizon'])).values
    assert list(values[0].double_array_value) == [300.0] and values[1].integer_value == 10
    n = len(status)
    time.sleep(0.01)
    assert dkmpc_testing.spin_until(ros_node, lambda: len(status) > n + 10, 10)
    assert not any('retuned' in m.qp_status for m in status[n:])
    assert 'retuned q=[300.0]' in mpc.output()



def test_the_reference_publishes_the_new_path_when_its_trajectory_changes(ros_node):
    """The reference node in-process, its path heard over DDS: trajectory O -> T publishes T at once;
    a size out of range or a path outside the box is refused, and the running path stays."""
    from nav_msgs.msg import Path
    from rclpy.qos import DurabilityPolicy

    from dkmpc_common.conversions import path_to_arrays
    from dkmpc_controller.reference_node import ReferenceNode
    from dkmpc_controller.trajectories import make_trajectory
    paths = []
    ros_node.create_subscription(Path, topics.REFERENCE, paths.append, QoSProfile(
        depth=5, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    ref = ReferenceNode(context=ros_node.context)
    try:
        assert dkmpc_testing.spin_both(ros_node, ref, lambda: len(paths) == 1, 10.0)
        r = ref.set_parameters([Parameter('trajectory', value='T'), Parameter('duration_s', value=10.0)])
        assert all(x.successful for x in r), [x.reason for x in r]
        assert dkmpc_testing.spin_both(ros_node, ref, lambda: len(paths) == 3, 10.0)   # one path per change
        t, xyz = path_to_arrays(paths[-1])
        t_T, xyz_T = make_trajectory('T', duration=10.0)
        np.testing.assert_allclose(xyz, xyz_T, atol=1e-9)
        assert t[0] > time.time() + 1.0              # start_delay_s (2 s) after the change
        bad = ref.set_parameters([Parameter('size', value=5.0)])[0]
        assert not bad.successful and bad.reason == 'reference: size = 5.0 is outside [0.0, 1.0] m'
        bad = ref.set_parameters([Parameter('centre', value=[0.0, 0.0, 0.9])])[0]
        assert not bad.successful and 'is outside the plausible volume' in bad.reason, bad.reason
        ro = ref.set_parameters([Parameter('plausible.max_m', value=[1.0, 1.0, 1.0])])[0]
        assert not ro.successful and 'the box guards against a path in the wrong unit' in ro.reason
        dkmpc_testing.spin_both(ros_node, ref, lambda: False, 0.5)
        assert len(paths) == 3 and ref.get_parameter('trajectory').value == 'T'
    finally:
        ref.destroy_node()
