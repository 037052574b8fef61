"""chordata_driver robot.launch.yaml through the workspace's ros2 launch, with the hardware faked at the
boundary the other driver tests use: the valve microcontroller (FakeValveMCU on a pty) and the camera
(test/fake_libmtc.c as libMTC.so, replaying frames from the mtc_camera folders)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from geometry_msgs.msg import PointStamped
from rclpy.qos import qos_profile_sensor_data

import dkmpc_testing
from chordata_driver import serial_protocol as sp
from chordata_driver.testing.fake_valve_mcu import FakeValveMCU
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_msgs.msg import PressureCommand, PressureState
from dkmpc_ros import qos

ROS2 = Path(__file__).resolve().parents[3] / 'tools' / 'bin' / 'ros2'


@pytest.mark.graph
def test_robot_launch_drives_the_valves_publishes_tips_and_vents_first_on_ctrl_c(ros_node, tmp_path, libmtc,
                                                                                 mtc_camera):
    rows = [(0.05 * i, 2.0 * (i % 10), 0.0, 400.0, 0, 0, 0, 1, 1) for i in range(200)]
    calib_dir, marker_dir = mtc_camera(rows)
    cal = tmp_path / 'tracker_calibration.yaml'
    cal.write_text('tracker:\n  ros__parameters:\n    calibration:\n      translation_m: [0.0, 0.0, 0.8]\n'
                   '      rotation_xyzw: [1.0, 0.0, 0.0, 0.0]\n')
    tips, states = [], []
    ros_node.create_subscription(PointStamped, topics.resolved(topics.TIP), tips.append, qos_profile_sensor_data)
    ros_node.create_subscription(PressureState, topics.resolved(topics.PRESSURE_STATE), states.append, qos_profile_sensor_data)
    pub = ros_node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), qos.STREAM_OUT)
    log = open(tmp_path / 'launch.log', 'w')
    with FakeValveMCU() as dev:
        p = subprocess.Popen([sys.executable, str(ROS2), 'launch', 'chordata_driver', 'robot.launch.yaml',
                              f'serial_port:={dev.port}', f'mtc_library:={libmtc}', f'calibration_dir:={calib_dir}',
                              f'marker_dir:={marker_dir}', 'marker_name:=tip', f'calibration:={cal}'],
                             stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        out = lambda: (tmp_path / 'launch.log').read_text()
        try:
            assert dkmpc_testing.wait_for_subscribers(ros_node, pub, 1, timeout=60), out()
            assert dkmpc_testing.spin_until(ros_node, lambda: len(tips) >= 10, 60), out()
            z = cv.point_to_array(tips[-1].point)[2]
            assert z == pytest.approx(0.4, abs=1e-6)                      # the calibration file was loaded
            for _ in range(20):                                           # 1 s of commands at 20 Hz
                pub.publish(cv.pressure_command([10.0] * 9, time.time_ns()))
                dkmpc_testing.spin_for(ros_node, 0.05)
            assert any(not s.vented and max(s.setpoints_kpa) > 0 for s in states), out()
            received = dev.snapshot()[0]
            assert received and max(max(r.kpa) for r in received) > 0
        finally:
            os.killpg(p.pid, signal.SIGINT)
            rc = p.wait(timeout=60)
            log.close()
        text = out()
        assert rc == 0, text
        assert dev.snapshot()[0][-1].type == sp.VENT                       # vented on the way out
    # the valves (started last) are stopped first, before the tracker
    assert text.index("sending signal 'SIGINT' to process[valves-2]") < \
        text.index("[INFO] [valves-2]: process has finished cleanly") < \
        text.index("sending signal 'SIGINT' to process[tracker-1]"), text
