"""Test helper (not a package entry point): publishes N messages of each dkmpc_msgs type and
serves /dkmpc/encode and /dkmpc/decode with a fixed toy lifting z = [x, y, z, x*y]."""
import sys

import rclpy
from geometry_msgs.msg import Point
from rclpy.executors import ExternalShutdownException
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from dkmpc_common import topics
from dkmpc_msgs.msg import ControllerStatus, PressureCommand, PressureState
from dkmpc_msgs.srv import Decode, Encode

N = int(sys.argv[1]) if len(sys.argv) > 1 else 20


def main():
    rclpy.init()
    node = rclpy.create_node('interfaces_talker')
    qos = QoSProfile(depth=N, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    pubs = {
        'cmd': node.create_publisher(PressureCommand, topics.resolved(topics.PRESSURE_CMD), qos),
        'state': node.create_publisher(PressureState, topics.resolved(topics.PRESSURE_STATE), qos),
        'status': node.create_publisher(ControllerStatus, topics.resolved(topics.STATUS), qos),
    }

    def encode(req, resp):
        if any(p.x != p.x for p in req.points):
            resp.success, resp.message = False, 'NaN in request'
            return resp
        resp.latent = [v for p in req.points for v in (p.x, p.y, p.z, p.x * p.y)]
        resp.latent_dim, resp.model_id, resp.success = 4, 'toy-model', True
        return resp

    def decode(req, resp):
        d = req.latent_dim
        resp.points = [Point(x=req.latent[i], y=req.latent[i + 1], z=req.latent[i + 2])
                       for i in range(0, len(req.latent), d)]
        resp.model_id, resp.success = 'toy-model', True
        return resp

    node.create_service(Encode, topics.resolved(topics.ENCODE), encode)
    node.create_service(Decode, topics.resolved(topics.DECODE), decode)
    state = {'sent': 0}

    def tick():
        # Start only once the listener has subscribed to all three topics (no lost first messages).
        if state['sent'] >= N or any(p.get_subscription_count() == 0 for p in pubs.values()):
            return
        i = state['sent']
        stamp = node.get_clock().now().to_msg()
        c = PressureCommand()
        c.header.stamp, c.pressures_kpa = stamp, [float(i)] * 9
        s = PressureState()
        s.header.stamp, s.pressures_kpa, s.setpoints_kpa = stamp, [float(i)] * 9, [float(i)] * 9
        s.vented, s.status = False, 'ok'
        st = ControllerStatus()
        st.header.stamp, st.controller, st.qp_iterations, st.tracking_error_m = stamp, 'test', i, 0.001 * i
        pubs['cmd'].publish(c)
        pubs['state'].publish(s)
        pubs['status'].publish(st)
        state['sent'] += 1

    node.create_timer(0.01, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
