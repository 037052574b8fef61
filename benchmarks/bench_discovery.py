#!/usr/bin/env python3
"""How long a new participant (a `ros2` command, a node starting) takes to see the nodes already running.

Starts --nodes idle nodes (one process each), measures their CPU while alone (--idle-s: what the
announcements cost), then --tries times a fresh process that creates a node
and polls the graph until it sees every one of them: the time from its create_node to the last one
seen, once with the workspace's Fast DDS profile (src/dkmpc_ros/config/fastdds.xml) and once with the
same profile without its participant section (Fast DDS's 3 s announcement period), unless --only-workspace.

On loopback a new participant often does not hear the others' answer to its first announcement and
learns of each only at its next periodic announcement: that period bounds the wait.
"""
import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / 'src' / 'dkmpc_ros' / 'config' / 'fastdds.xml'

IDLE = '''
import sys, rclpy
from rclpy.executors import ExternalShutdownException
rclpy.init()
node = rclpy.create_node(sys.argv[1])
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
'''

PROBE = '''
import sys, time
import rclpy
rclpy.init()
node = rclpy.create_node('_bench_discovery_probe', start_parameter_services=False)
t0 = time.monotonic()
want, seen = set(sys.argv[1].split(',')), set()
while time.monotonic() - t0 < 10.0 and seen != want:
    seen |= want & set(node.get_node_names())
    time.sleep(0.005)
print(f'{time.monotonic() - t0:.3f}' if seen == want else 'missing')
'''


def default_announcements(profile: Path, tmp: Path) -> Path:
    """The profile without its <participant> section: Fast DDS's own announcement period."""
    text = re.sub(r'\s*<participant .*?</participant>', '', profile.read_text(), flags=re.S)
    out = tmp / 'fastdds_default_announcements.xml'
    out.write_text(text)
    return out


def cpu_s(pid):
    """User + system CPU seconds of a process so far (Linux /proc)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def measure(profile, nodes, tries, idle_s, env):
    env = dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    names = [f'bench_discovery_idle_{i}' for i in range(nodes)]
    procs = [subprocess.Popen([sys.executable, '-c', IDLE, n], env=env, stderr=subprocess.DEVNULL)
             for n in names]
    try:
        time.sleep(5.0)                                     # the idle nodes know each other
        c0 = sum(cpu_s(p.pid) for p in procs)
        time.sleep(idle_s)                                  # what the announcements cost them, alone
        idle = (sum(cpu_s(p.pid) for p in procs) - c0) / idle_s / nodes
        times = []
        for _ in range(tries):
            r = subprocess.run([sys.executable, '-c', PROBE, ','.join(names)], env=env, capture_output=True,
                               text=True, timeout=60)
            out = r.stdout.strip()
            times.append(float(out) if re.fullmatch(r'[0-9.]+', out) else float('inf'))
        return times, idle
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(timeout=10)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--nodes', type=int, default=5, help='idle nodes already running (default 5)')
    ap.add_argument('--tries', type=int, default=20, help='fresh participants, one after the other (default 20)')
    ap.add_argument('--idle-s', type=float, default=20.0, help='seconds over which the idle nodes\' CPU is '
                    'measured (default 20)')
    ap.add_argument('--only-workspace', action='store_true', help="only the workspace's profile")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / 'tools' / 'testing'))
    import dkmpc_testing  # a ROS_DOMAIN_ID no test run here holds
    claim = dkmpc_testing.claim_domain_id()
    env = dict(os.environ, ROS_DOMAIN_ID=str(claim.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    with tempfile.TemporaryDirectory() as d:
        runs = [('workspace profile (fastdds.xml)', PROFILE)]
        if not args.only_workspace:
            runs.append(("Fast DDS's announcement period (3 s)", default_announcements(PROFILE, Path(d))))
        for label, profile in runs:
            t, idle = measure(profile, args.nodes, args.tries, args.idle_s, env)
            print(f'{label}: all {args.nodes} nodes seen after median {statistics.median(t):.2f} s, '
                  f'max {max(t):.2f} s ({args.tries} tries; {sum(x == float("inf") for x in t)} missed one in 10 s); '
                  f'an idle node used {idle * 100:.2f} % of a core', flush=True)


if __name__ == '__main__':
    main()
