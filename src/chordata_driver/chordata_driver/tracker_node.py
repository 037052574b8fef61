"""ROS glue for the tip tracker: `ros2 run chordata_driver tracker --ros-args --params-file tracker.yaml`.

A reader thread takes frames from the backend (mtc: libMTC.so, udp: datagrams), TrackerCore turns
them into tip samples in chordata_base; each is published as PointStamped (metres, best-effort
sensor QoS, stamped with the frame time mapped to ROS time) and optionally PoseStamped.  A frame
without the marker publishes nothing and counts a dropout, a tip outside plausible.min_m..max_m
publishes nothing and warns; /diagnostics reports frame rate, dropouts, implausible tips,
malformed input and latency.
"""
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.node import Node

from chordata_driver.settings import TrackerSettings, build_tracker
from dkmpc_ros import conversions as cv
from dkmpc_ros import qos
from dkmpc_ros.node_main import run_node
from dkmpc_ros.params import declare_settings

DIAG_NAME = 'chordata_driver: tracker'


class TrackerNode(Node):
    def __init__(self, **kwargs):
        super().__init__('tracker', **kwargs)
        self.s = s = declare_settings(self, TrackerSettings)
        self.backend, self.core = build_tracker(s)          # ValueError names what is wrong
        self.tip_pub = self.create_publisher(PointStamped, s.tip_topic, qos.SENSOR)
        self.pose_pub = self.create_publisher(PoseStamped, s.pose_topic, qos.SENSOR) if s.publish_pose else None
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', qos.DIAGNOSTICS)
        self.backend.open()
        self.core.clock.epoch_s = self.backend.epoch_s
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.errors = 0
        self.last_error = ''
        self.create_timer(s.diagnostics_period_s, self.publish_diagnostics)
        self._thread = threading.Thread(target=self._read_loop, name='tracker-reader', daemon=True)
        self._thread.start()
        where = f' on udp {self.backend.host}:{self.backend.port}' if s.backend == 'udp' else ''
        self.get_logger().info(f'tracker: backend {s.backend}{where}, publishing {s.tip_topic} in {s.frame_id}')

    def now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _read_loop(self):
        timeout = self.s.read_timeout_s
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
            n_implausible = self.core.counters['implausible']
            sample = self.core.process(frame, arrival)
            warning = self.core.counters['implausible'] > n_implausible and self.core.implausible_message()
        if warning:
            self.get_logger().warn(warning, throttle_duration_sec=5.0)
        if sample is None:
            return
        t_ns = cv.to_ns(sample.stamp_s)
        self.tip_pub.publish(cv.point_stamped(sample.position_m, t_ns, self.s.frame_id))
        if self.pose_pub is not None and sample.orientation_xyzw is not None:
            self.pose_pub.publish(cv.pose_stamped(sample.position_m, sample.orientation_xyzw, t_ns, self.s.frame_id))

    def publish_diagnostics(self):
        now = self.now_s()
        with self._lock:
            level, msg, d = self.core.report(now, self.errors, self.last_error)
            d.update(self.backend.stats)
            d['backend_errors'] = self.errors
            d['last_error'] = self.last_error or getattr(self.backend, 'last_error', '')
        self.diag_pub.publish(cv.diagnostic_array(DIAG_NAME, f'tracker/{self.s.backend}', level, msg, d,
                                                  cv.to_ns(now)))

    def on_exit(self):
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.backend.close()


def main(args=None):
    return run_node('ros2 run chordata_driver tracker', TrackerNode, [TrackerSettings], __doc__, args)


if __name__ == '__main__':
    sys.exit(main())
