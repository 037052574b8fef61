"""ROS glue for the tip tracker: `ros2 run chordata_driver tracker --ros-args --params-file tracker.yaml`.

A reader thread takes frames from the backend (mtc: libMTC.so, udp: datagrams), TrackerCore turns
them into tip samples in chordata_base; each is published as PointStamped (metres, best-effort
sensor QoS, stamped with the frame time mapped to ROS time) and optionally PoseStamped.  A frame
without the marker publishes nothing and counts a dropout; /diagnostics reports frame rate,
dropouts, malformed input and latency.
"""
import sys
import threading

import rclpy
from rclpy.utilities import remove_ros_args
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from chordata_driver import conversions as conv
from chordata_driver import ros_params
from chordata_driver.settings import TRACKER_PARAMS, parse_cli, build_tracker

DIAG_NAME = 'chordata_driver: tracker'


class TrackerNode(Node):
    def __init__(self, **kwargs):
        super().__init__('tracker', **kwargs)
        ros_params.declare(self, TRACKER_PARAMS)
        self.p = p = ros_params.values(self, TRACKER_PARAMS)
        self.backend, self.core = build_tracker(p)          # ValueError names what is wrong
        self.tip_pub = self.create_publisher(PointStamped, p['tip_topic'], qos_profile_sensor_data)
        self.pose_pub = (self.create_publisher(PoseStamped, p['pose_topic'], qos_profile_sensor_data)
                         if p['publish_pose'] else None)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.backend.open()
        self.core.clock.epoch_s = self.backend.epoch_s
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.errors = 0
        self.last_error = ''
        self._last_arrival = None
        self.create_timer(p['diagnostics_period_s'], self.publish_diagnostics)
        self._thread = threading.Thread(target=self._read_loop, name='tracker-reader', daemon=True)
        self._thread.start()
        where = f' on udp {self.backend.host}:{self.backend.port}' if p['backend'] == 'udp' else ''
        self.get_logger().info(f'tracker: backend {p["backend"]}{where}, publishing {p["tip_topic"]} '
                               f'in {p["frame_id"]}')

    def now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _read_loop(self):
        timeout = self.p['read_timeout_s']
        while not self._stop.is_set():
            try:
                self._read_one(timeout)
            except Exception as e:          # the device failed: report, wait, try again
                with self._lock:
                    self.errors += 1
                    self.last_error = f'{type(e).__name__}: {e}'
                self.get_logger().error(self.last_error, throttle_duration_sec=5.0)
                self._stop.wait(0.5)

    def _read_one(self, timeout):
        frame = self.backend.read_frame(timeout)
        if frame is None:
            return
        arrival = self.now_s()
        with self._lock:
            self._last_arrival = arrival
            sample = self.core.process(frame, arrival)
        if sample is None:
            return
        self.tip_pub.publish(conv.point_stamped(sample.position_m, sample.stamp_s, self.p['frame_id']))
        if self.pose_pub is not None and sample.orientation_xyzw is not None:
            self.pose_pub.publish(conv.pose_stamped(sample.position_m, sample.orientation_xyzw,
                                                    sample.stamp_s, self.p['frame_id']))

    def publish_diagnostics(self):
        now = self.now_s()
        with self._lock:
            d = self.core.diagnostics()
            d.update(self.backend.stats)
            d['backend_errors'] = self.errors
            d['last_error'] = self.last_error or getattr(self.backend, 'last_error', '')
            last = self._last_arrival
        if self.errors and (last is None or now - last > self.p['stale_after_s']):
            level, msg = conv.ERROR, 'device error: ' + self.last_error
        elif last is None or now - last > self.p['stale_after_s']:
            level, msg = conv.WARN, 'no frames'
        elif d['published'] == 0:
            level, msg = conv.WARN, 'marker not seen'
        else:
            level, msg = conv.OK, f'{d["frame_rate_hz"]} Hz'
        self.diag_pub.publish(conv.diagnostic_array(now, DIAG_NAME, f'tracker/{self.p["backend"]}',
                                                    level, msg, d))

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.backend.close()


def main(args=None):
    argv = sys.argv if args is None else args
    parse_cli('ros2 run chordata_driver tracker', __doc__, TRACKER_PARAMS, remove_ros_args(argv)[1:])
    rclpy.init(args=args)
    node = None
    try:
        node = TrackerNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, OSError, RuntimeError) as e:
        print(f'tracker: {e}', file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
