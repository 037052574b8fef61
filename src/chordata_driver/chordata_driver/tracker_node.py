"""ROS glue for the tip tracker: `ros2 run chordata_driver tracker --ros-args --params-file tracker.yaml`.

A lifecycle node (like the valves): configure opens the tracker device (mtc: libMTC.so, udp: binds
the socket) and starts the reader thread, activate publishes, deactivate stops publishing (frames
are still read and counted), cleanup and shutdown close the device.  autostart (default true)
configures and activates at start, so `ros2 run chordata_driver tracker` by hand publishes at once;
autostart:=false waits for the lifecycle services (/tracker/change_state).
TrackerCore turns frames into tip samples in chordata_base; each is published as PointStamped
(metres, best-effort sensor QoS, stamped with the frame time mapped to ROS time) and optionally
PoseStamped.  A frame without the marker publishes nothing and counts a dropout, a tip outside
plausible.min_m..max_m publishes nothing and warns; /diagnostics reports frame rate, dropouts,
implausible tips, malformed or refused input, the device clock's offset and drift, and latency.
"""
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import TransitionCallbackReturn

from chordata_driver.settings import TrackerSettings, build_tracker
from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_common.arm_geometry import PlausibleVolume
from dkmpc_ros import qos
from dkmpc_ros.node_main import run_node
from dkmpc_ros.params import declare_settings

DIAG_NAME = 'chordata_driver: tracker'


class TrackerNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__('tracker', **kwargs)
        self.s = s = declare_settings(self, TrackerSettings, on_change=self.on_change)
        self.backend, self.core = build_tracker(s)          # ValueError names what is wrong (at start)
        self.tip_pub = self.create_publisher(PointStamped, s.tip_topic, qos.STREAM_OUT)
        self.pose_pub = self.create_publisher(PoseStamped, s.pose_topic, qos.STREAM_OUT) if s.publish_pose else None
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        self.opened = False
        self.active = False
        self.errors = 0
        self.last_error = ''
        self.configure_error = ''
        self.create_timer(s.diagnostics_period_s, self.publish_diagnostics)
        if s.autostart:
            self.trigger_configure()
            if not self.opened:
                self.on_exit()
                raise RuntimeError(f'configure failed: {self.configure_error}')
            self.trigger_activate()

    def on_change(self, new, names):
        """plausible.min_m / max_m changed: the box is built here (ValueError: refused, the old one stays)
        and swapped in with one assignment, which the reader thread sees at its next frame."""
        box = PlausibleVolume(new.plausible.min_m, new.plausible.max_m, 'plausible')
        self.s = new
        if self.core is not None:
            self.core.plausible = box
        self.get_logger().info(f'plausible volume now {box.describe()}')

    def now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    # -- lifecycle -----------------------------------------------------------------------------
    def on_configure(self, state):
        s = self.s
        try:
            if self.backend is None:                       # configured again after a cleanup
                self.backend, self.core = build_tracker(s)
            self.backend.open()
        except Exception as e:          # noqa: BLE001 - any failure of a device or its library: said, not raised
            self.configure_error = f'{type(e).__name__}: {e}'
            self.get_logger().error(f'configure failed: {self.configure_error}')
            try:
                self.backend.close()
            except Exception:                              # noqa: BLE001 - nothing more to release
                pass
            return TransitionCallbackReturn.FAILURE
        self.opened = True
        self.core.clock.epoch_s = self.backend.epoch_s
        self._stop.clear()
        self._thread = threading.Thread(target=self._read_loop, name='tracker-reader', daemon=True)
        self._thread.start()
        where = f' on udp {self.backend.host}:{self.backend.port}' if s.backend == 'udp' else ''
        self.get_logger().info(f'configured: backend {s.backend}{where}, clock {self.core.clock.mode}')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        self.active = True
        self.get_logger().info(f'active: publishing {self.s.tip_topic} in {self.s.frame_id}')
        return super().on_activate(state)

    def on_deactivate(self, state):
        self.active = False
        self.get_logger().info('inactive: reading frames, publishing nothing')
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        self._release()
        self.backend = None                                # a new one on the next configure
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state):
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _release(self):
        self.active = False
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.opened:
            self.backend.close()
            self.opened = False

    # -- data ----------------------------------------------------------------------------------
    def _read_loop(self):
        timeout = self.s.read_timeout_s
        while not self._stop.is_set():
            try:
                self._read_one(timeout)
            except Exception as e:  # noqa: BLE001 - the device failed, whatever the error: report, wait, retry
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
        if sample is None or not self.active:
            return
        t_ns = cv.to_ns(sample.stamp_s)
        self.tip_pub.publish(cv.point_stamped(sample.position_m, t_ns, self.s.frame_id))
        if self.pose_pub is not None and sample.orientation_xyzw is not None:
            self.pose_pub.publish(cv.pose_stamped(sample.position_m, sample.orientation_xyzw, t_ns, self.s.frame_id))

    def publish_diagnostics(self):
        now = self.now_s()
        if self.core is None or not self.opened:
            level, msg, d = cv.WARN, 'unconfigured' + (f' ({self.configure_error})' if self.configure_error else ''), {}
        else:
            with self._lock:
                level, msg, d = self.core.report(now, self.errors, self.last_error)
                d.update(self.backend.diagnostics())
                d['backend_errors'] = self.errors
                d['last_error'] = self.last_error or getattr(self.backend, 'last_error', '')
            if not self.active and level == cv.OK:
                level, msg = cv.WARN, 'inactive: reading frames, publishing nothing'
        d['active'] = self.active
        self.diag_pub.publish(cv.diagnostic_array(DIAG_NAME, f'tracker/{self.s.backend}', level, msg, d,
                                                  cv.to_ns(now)))

    def on_exit(self):
        """Stop the reader and close the device whatever the lifecycle state."""
        self._release()


# what --help says, for users (the module docstring above is for developers)
HELP = """The tip tracker of the real arm: frames from the MicronTracker (backend mtc, its SDK's libMTC.so)
or from another program over UDP (backend udp), turned into the tip in chordata_base and published
on chordata/tip (metres).  A tip outside plausible.min_m..plausible.max_m (a unit or calibration
mistake) is not published and /diagnostics warn; the box may change while it runs (ros2 param set
/tracker plausible.max_m ...).  Hardware values and the calibration have no defaults; start from
config/tracker.yaml and the output of calibrate.
"""


def main(args=None):
    return run_node('ros2 run chordata_driver tracker', TrackerNode, [TrackerSettings], HELP, args)


if __name__ == '__main__':
    sys.exit(main())
