"""Graph test: the valve driver (serial backend, fake MCU on a pty) and the tracker (udp backend)
as processes, a command publisher and a UDP sender here, checks on what the device received and
what the tracker published; and the processes' start and end (a bad calibration, SIGTERM)."""
import math
import os
import signal
import socket
import time

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

import dkmpc_testing
from chordata_driver import serial_protocol as sp
from chordata_driver.testing.fake_valve_mcu import FakeValveMCU, RandomFaults
from chordata_driver.udp_backend import format_datagram
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_msgs.msg import PressureCommand, PressureState

CONFIG = os.path.join(get_package_share_directory('chordata_driver'), 'config')
MAX_KPA, RATE, STEP_DT = 30.0, 100.0, 0.02     # STEP_DT = 1 / rate_hz: at most 2 kPa per frame
Q = 0.01 + 1e-9


def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


@pytest.mark.graph
def test_valves_and_tracker_processes(ros_node, launch):
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    port = free_udp_port()
    with FakeValveMCU(faults=RandomFaults(7, drop_ack=0.02, corrupt_ack=0.02)) as dev:
        valves = launch('chordata_driver', 'valves', '--ros-args', '--params-file', f'{CONFIG}/valves.yaml',
                        '-p', 'backend:=serial', '-p', f'serial.port:={dev.port}', '-p', 'autostart:=true',
                        '-p', 'serial.ack_timeout_s:=0.1', '-p', f'limits.max_kpa:=[{MAX_KPA}]',
                        '-p', f'max_rate_kpa_s:={RATE}', '-p', f'max_step_dt_s:={STEP_DT}',
                        '-p', 'watchdog_timeout_s:=0.5', '-p', 'diagnostics_period_s:=0.2')
        tracker = launch('chordata_driver', 'tracker', '--ros-args', '--params-file', f'{CONFIG}/tracker.yaml',
                         '-p', 'backend:=udp', '-p', f'udp.port:={port}', '-p', 'diagnostics_period_s:=0.2',
                         '-p', 'calibration.translation_m:=[0.0, 0.0, 0.1]',
                         '-p', 'calibration.rotation_xyzw:=[1.0, 0.0, 0.0, 0.0]')     # 180 deg about x
        tips, states, diags = [], [], {}
        ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), tips.append, qos_profile_sensor_data)
        ros_node.create_subscription(PressureState, topics.resolved(topics.PRESSURE_STATE), states.append,
                                     qos_profile_sensor_data)
        ros_node.create_subscription(DiagnosticArray, '/diagnostics',
                                     lambda m: diags.update({s.name: m for s in m.status}), 10)
        pub = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.RELIABLE))
        assert dkmpc_testing.wait_for_subscribers(ros_node, pub, 1, timeout=60), valves.output()
        assert dkmpc_testing.wait_for_publishers(ros_node, topics.resolved(topics.TIP), 1, timeout=60), tracker.output()
        assert dkmpc_testing.spin_until(ros_node, lambda: 'chordata_driver: tracker' in diags
                                        and 'chordata_driver: valves' in diags, 30), tracker.output()

        # 1.5 s at 20 Hz: commands (one out of range, one NaN) and tracker frames (two unseen, one malformed)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sent = {}
        target = [50.0, 10.0, 20.0, 0.0, 5.0, 30.0, 25.0, 15.0, 1.0]
        try:
            for k in range(30):
                cmd = [math.nan] * 9 if k == 10 else target
                pub.publish(cv.pressure_command(cmd, time.time_ns()))
                t = round(time.time(), 6)
                if k in (5, 6):
                    tx.sendto(format_datagram(t), ('127.0.0.1', port))
                elif k == 7:
                    tx.sendto(b'1.0 2.0 nonsense', ('127.0.0.1', port))
                else:
                    p = np.array([0.01 * k, -0.02, 0.3])
                    sent[t] = p
                    tx.sendto(format_datagram(t, p), ('127.0.0.1', port))
                dkmpc_testing.spin_for(ros_node, 0.05)
        finally:
            tx.close()
        # then silence: the driver's watchdog must vent
        assert dkmpc_testing.spin_until(ros_node, lambda: states and states[-1].vented
                                        and 'watchdog' in states[-1].status, 20), valves.output()

        def tracker_diag_final():
            v = cv.diagnostic_values(diags.get('chordata_driver: tracker', DiagnosticArray()),
                                       'chordata_driver: tracker')
            return v.get('frames') == '29' and v
        assert dkmpc_testing.spin_until(ros_node, tracker_diag_final, 20), tracker.output()
        tv = tracker_diag_final()
        assert valves.alive() and tracker.alive()
        received, violations, counts = dev.snapshot()
        assert valves.stop() == 0 and tracker.stop() == 0            # Ctrl-C
        assert dev.snapshot()[0][-1].type == sp.VENT                   # the driver vents on exit

    # the device: never above the limit, rises bounded by the rate limit, target reached, vented at the end
    assert violations == []
    values = np.array([r.kpa for r in received])
    assert values.max() <= MAX_KPA
    assert np.all(np.diff(values, axis=0) <= RATE * STEP_DT + Q)
    clamped = np.clip(target, 0.0, MAX_KPA)
    assert np.any(np.all(np.abs(values - clamped) <= Q, axis=1)), values[-5:]
    assert np.all(values[-1] == 0.0)
    assert counts['requests'] > 30
    # the tracker: calibrated tips, stamped with the frame time; dropouts and malformed counted
    assert tv['dropouts'] == '2' and tv['malformed'] == '1' and tv['published'] == '27'
    assert len(tips) >= 20
    for m in tips:
        t = round(cv.stamp_s(m), 6)
        assert t in sent, t
        x, y, z = sent[t]
        assert cv.point_to_array(m.point) == pytest.approx([x, 0.02, 0.1 - 0.3], abs=1e-9)
        assert m.header.frame_id == 'chordata_base'


@pytest.mark.graph
def test_valves_lifecycle_through_its_services(ros_node, launch):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    def call(client, request, tries=1):
        # only idempotent requests go more than once (see dkmpc_testing.call_service)
        return dkmpc_testing.call_service(ros_node, client, request, tries=tries)

    def change(transition_id):
        return call(change_client, ChangeState.Request(transition=Transition(id=transition_id))).success

    with FakeValveMCU() as dev:
        valves = launch('chordata_driver', 'valves', '--ros-args', '--params-file', f'{CONFIG}/valves.yaml',
                        '-p', 'backend:=serial', '-p', f'serial.port:={dev.port}', '-p', 'serial.ack_timeout_s:=0.1')
        change_client = ros_node.create_client(ChangeState, '/valves/change_state')
        state_client = ros_node.create_client(GetState, '/valves/get_state')
        assert call(state_client, GetState.Request(), tries=3).current_state.label == 'unconfigured', valves.output()
        assert dev.snapshot()[0] == []                                # nothing opened before configure
        assert change(Transition.TRANSITION_CONFIGURE)
        assert [r.type for r in dev.snapshot()[0]] == [sp.VENT]
        assert change(Transition.TRANSITION_ACTIVATE)
        pub = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.RELIABLE))
        assert dkmpc_testing.wait_for_subscribers(ros_node, pub, 1, timeout=30)

        def commanded():
            pub.publish(cv.pressure_command([12.0] * 9, time.time_ns()))
            dkmpc_testing.spin_for(ros_node, 0.05)
            rec = dev.snapshot()[0]
            return rec[-1].kpa == pytest.approx((12.0,) * 9)
        assert dkmpc_testing.spin_until(ros_node, commanded, 30), valves.output()
        assert change(Transition.TRANSITION_DEACTIVATE)
        rec = dev.snapshot()[0]
        assert rec[-1].type == sp.VENT
        dkmpc_testing.spin_for(ros_node, 0.3)
        assert len(dev.snapshot()[0]) == len(rec)                    # inactive: silent
        assert call(state_client, GetState.Request()).current_state.label == 'inactive'
        assert change(Transition.TRANSITION_CLEANUP)
        assert call(state_client, GetState.Request()).current_state.label == 'unconfigured'
        _, violations, _ = dev.snapshot()
        assert valves.stop() == 0
    assert violations == []


@pytest.mark.parametrize('q, words', [('[0.0, 0.0, 0.0, 0.0]', 'is a zero quaternion (norm 0)'),
                                      ('[1.0, 0.0, 0.0, 1.0]', 'has norm 1.41421, not 1: normalise it')])
def test_tracker_refuses_a_bad_calibration_quaternion(launch, q, words):
    proc = launch('chordata_driver', 'tracker', '--ros-args', '-p', 'backend:=udp', '-p', 'udp.port:=0',
                  '-p', 'calibration.translation_m:=[0.0, 0.0, 0.8]', '-p', f'calibration.rotation_xyzw:={q}')
    assert proc.wait(timeout=30) == 2, proc.output()
    out = dkmpc_testing.without_dds_log(proc.output())
    assert f'calibration.rotation_xyzw {q} {words}' in out and 'Traceback' not in out, out
    assert len([line for line in out.splitlines() if line.strip()]) == 1, out


@pytest.mark.graph
def test_valves_vent_on_sigterm_under_pressure(ros_node, launch):
    """README: the process vents on exit; SIGTERM (systemd, docker stop, a launch file) as Ctrl-C."""
    with FakeValveMCU() as dev:
        valves = launch('chordata_driver', 'valves', '--ros-args', '-p', 'backend:=serial',
                        '-p', f'serial.port:={dev.port}', '-p', 'autostart:=true', '-p', 'serial.ack_timeout_s:=0.1',
                        '-p', 'watchdog_timeout_s:=5.0')
        pub = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.RELIABLE))
        assert dkmpc_testing.wait_for_subscribers(ros_node, pub, 1, timeout=30), valves.output()

        def pressurised():
            pub.publish(cv.pressure_command([12.0] * 9, time.time_ns()))
            dkmpc_testing.spin_for(ros_node, 0.05)
            rec = dev.snapshot()[0]
            return rec and rec[-1].kpa == pytest.approx((12.0,) * 9)
        assert dkmpc_testing.spin_until(ros_node, pressurised, 30), valves.output()
        valves.signal(signal.SIGTERM)
        assert valves.wait(timeout=10) == 0, valves.output()
        assert dev.snapshot()[0][-1].type == sp.VENT, valves.output()
