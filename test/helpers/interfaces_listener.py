"""Test helper (not a package entry point): counts the talker's messages of each type, calls
/dkmpc/encode and /dkmpc/decode, and prints one JSON line with what it saw."""
import json
import sys
import time
from pathlib import Path

import rclpy
from geometry_msgs.msg import Point
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from dkmpc_common import topics
from dkmpc_msgs.msg import ControllerStatus, PressureCommand, PressureState
from dkmpc_msgs.srv import Decode, Encode

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'tools' / 'testing'))   # pytest's pythonpath
from dkmpc_testing import call_service

N = int(sys.argv[1]) if len(sys.argv) > 1 else 20
TIMEOUT = 30.0


def main():
    rclpy.init()
    node = rclpy.create_node('interfaces_listener')
    qos = QoSProfile(depth=N, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    seen = {'cmd': [], 'state': [], 'status': []}
    node.create_subscription(PressureCommand, topics.resolved(topics.PRESSURE_CMD),
                             lambda m: seen['cmd'].append(list(m.pressures_kpa)), qos)
    node.create_subscription(PressureState, topics.resolved(topics.PRESSURE_STATE),
                             lambda m: seen['state'].append([m.status, m.vented, list(m.setpoints_kpa)]), qos)
    node.create_subscription(ControllerStatus, topics.resolved(topics.STATUS),
                             lambda m: seen['status'].append([m.controller, m.qp_iterations]), qos)
    enc = node.create_client(Encode, topics.resolved(topics.ENCODE))
    dec = node.create_client(Decode, topics.resolved(topics.DECODE))
    out = {}
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline and min(len(v) for v in seen.values()) < N:
        rclpy.spin_once(node, timeout_sec=0.05)
    out['counts'] = {k: len(v) for k, v in seen.items()}
    out['first_cmd'] = seen['cmd'][0] if seen['cmd'] else None
    out['last_status'] = seen['status'][-1] if seen['status'] else None
    if enc.wait_for_service(timeout_sec=10.0):
        req = Encode.Request(points=[Point(x=1.0, y=2.0, z=3.0), Point(x=-1.0, y=0.5, z=0.0)])
        r = call_service(node, enc, req, timeout=10.0)
        out['encode'] = {'success': r.success, 'latent': list(r.latent), 'dim': r.latent_dim, 'model_id': r.model_id}
        d = call_service(node, dec, Decode.Request(latent=list(r.latent), latent_dim=r.latent_dim), timeout=10.0)
        out['decode'] = {'success': d.success, 'points': [[p.x, p.y, p.z] for p in d.points]}
    print(json.dumps(out), flush=True)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
