#!/usr/bin/env python3
"""Speed of the sim node as a process: the real-time factor it achieves over DDS.

Starts `ros2 run chordata_sim sim -p real_time_factor:=F` and measures the rate of /clock
against the wall clock for a few seconds (the graph tests check only that /clock runs).
"""
import argparse
import tempfile
import time

import rclpy
from rosgraph_msgs.msg import Clock

from dkmpc_common import conversions as cv
from dkmpc_common import topics
from dkmpc_ros.processes import Process


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--factor', type=float, default=4.0, help='real_time_factor (default 4)')
    ap.add_argument('--seconds', type=float, default=5.0, help='wall seconds measured (default 5)')
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node('bench_sim_node')
    clocks = []
    node.create_subscription(Clock, topics.CLOCK, lambda m: clocks.append((time.monotonic(), cv.time_to_ns(m.clock))), 10)
    with tempfile.TemporaryDirectory() as d:
        proc = Process.start_executable('chordata_sim', 'sim', ['--ros-args', '-p', f'real_time_factor:={args.factor}'],
                                        log_dir=d)
        try:
            deadline = time.monotonic() + 30.0
            while not clocks and time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.05)
            if not clocks:
                raise SystemExit(f'no /clock from the sim node:\n{proc.output()}')
            w0, c0 = clocks[-1]
            end = time.monotonic() + args.seconds
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
            w1, c1 = clocks[-1]
        finally:
            proc.stop()
    rate = (c1 - c0) * 1e-9 / (w1 - w0)
    print(f'sim node, real_time_factor {args.factor:g}: achieved {rate:.2f}x over {w1 - w0:.1f} s of wall time')
    node.destroy_node()
    rclpy.shutdown()


if __name__ == '__main__':
    main()
