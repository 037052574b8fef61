"""Two simulated arms in one domain, in namespaces /arm1 and /arm2 (`-r __ns:=/armN`), side by side:
each graph's topics move with it, each mpc commands only its own sim, and each arm tracks "O" at the
error one arm alone has, within the run-to-run scatter.  The controllers use the small deep model of
the `small_models` fixture (conftest.py)."""

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

import dkmpc_testing
from dkmpc_common import topics

pytestmark = pytest.mark.graph

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
DURATION_S, START_DELAY_S, SKIP_S = 12.0, 4.0, 2.0     # "O", 40 mm in 12 s, as test_two_hosts.py


def start_arm(launch, model, ns):
    """sim, mpc and reference of one arm, in namespace ns ('' : the root namespace, no remapping)."""
    remap = ['-r', f'__ns:={ns}'] if ns else []
    return [launch('chordata_sim', 'sim', '--ros-args', '-p', 'seed:=5', *remap),
            launch('dkmpc_controller', 'mpc', '--ros-args', '-p', f'model:={model}', '-p', 'encoder_check_timeout_s:=0.0',
                   *remap),
            launch('dkmpc_controller', 'reference', '--ros-args', '-p', 'trajectory:=O', '-p',
                   f'duration_s:={DURATION_S}', '-p', f'start_delay_s:={START_DELAY_S}', *remap)]


class Arm:
    """What the test node hears of one arm's graph: its status and its reference path."""

    def __init__(self, node, ns):
        from nav_msgs.msg import Path

        from dkmpc_msgs.msg import ControllerStatus
        self.ns, self.status, self.paths = ns, [], []
        name = lambda t: topics.resolved(t, ns or '/')
        node.create_subscription(ControllerStatus, name(topics.STATUS), self.status.append, RELIABLE)
        node.create_subscription(Path, name(topics.REFERENCE), self.paths.append, LATCHED)

    def path_span(self):
        p = self.paths[-1].poses
        s = lambda ps: ps.header.stamp.sec + ps.header.stamp.nanosec * 1e-9
        return s(p[0]), s(p[-1])

    def errors_mm(self):
        t0, t1 = self.path_span()
        st = lambda m: m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        return 1e3 * np.array([m.tracking_error_m for m in self.status
                               if t0 + SKIP_S <= st(m) <= t1 and m.qp_status.startswith('solved')])


def run_arms(ros_node, launch, model, namespaces):
    arms = [Arm(ros_node, ns) for ns in namespaces]
    procs = [p for ns in namespaces for p in start_arm(launch, model, ns)]
    assert dkmpc_testing.spin_until(ros_node, lambda: all(a.paths for a in arms), 90), 'no reference path'
    end = max(a.path_span()[1] for a in arms) + 1.0
    assert dkmpc_testing.spin_until(ros_node, lambda: ros_node.get_clock().now().nanoseconds * 1e-9 > end,
                                    DURATION_S + START_DELAY_S + 60)
    return arms, procs


def endpoints(node, topic):
    """(publisher, subscription) namespaces of the other processes' endpoints on ``topic``."""
    mine = node.get_name()
    pubs = {i.node_namespace for i in node.get_publishers_info_by_topic(topic) if i.node_name != mine}
    subs = {i.node_namespace for i in node.get_subscriptions_info_by_topic(topic) if i.node_name != mine}
    return pubs, subs


def test_two_namespaced_arms_run_side_by_side_without_crossing(ros_node, launch, small_models):
    model = small_models['deep']
    (single,), procs = run_arms(ros_node, launch, model, [''])
    e_single = single.errors_mm()
    for p in reversed(procs):                     # one arm alone first, then the two
        p.stop()
    assert dkmpc_testing.spin_until(ros_node, lambda: not any(endpoints(ros_node, topics.resolved(topics.TIP))), 20)

    arms, _ = run_arms(ros_node, launch, model, ['/arm1', '/arm2'])
    # each graph's topics are its own: the mpc of /armN is the only writer of /armN/chordata/pressure_cmd,
    # read only by the sim of /armN; nothing is on the root namespace's names
    for ns in ('/arm1', '/arm2'):
        for topic, (pub, sub) in [(topics.PRESSURE_CMD, ({ns}, {ns})), (topics.TIP, ({ns}, {ns})),
                                  (topics.PRESSURE_STATE, ({ns}, {ns})), (topics.REFERENCE, ({ns}, {ns}))]:
            assert endpoints(ros_node, topics.resolved(topic, ns)) == (pub, sub), (ns, topic)
    for topic in (topics.PRESSURE_CMD, topics.TIP, topics.REFERENCE, topics.STATUS):
        assert endpoints(ros_node, topics.resolved(topic)) == (set(), set()), topic
    # /diagnostics stays global: both sims and both mpcs write it
    assert endpoints(ros_node, topics.DIAGNOSTICS)[0] >= {'/arm1', '/arm2'}

    e = [a.errors_mm() for a in arms]
    print(f'\n"O" mean / median tip error, mm: one arm {e_single.mean():.2f} / {np.median(e_single):.2f}; '
          + '; '.join(f'{a.ns} {x.mean():.2f} / {np.median(x):.2f}' for a, x in zip(arms, e)))
    assert len(e_single) > 100 and all(len(x) > 100 for x in e)
    # within the scatter of repeated one-arm runs with this small model (test_two_hosts.py: up to 2x):
    # crossed commands (one sim driven by both mpcs) would be tens of millimetres
    for a, x in zip(arms, e):
        assert np.median(x) <= 2.0 * np.median(e_single) + 0.5, (a.ns, np.median(x), np.median(e_single))
