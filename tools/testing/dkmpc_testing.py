"""Helpers for the workspace's tests: domain ids, processes, spinning until a condition.

Tests that need several processes start the installed executables with subprocess (what
launch_testing would do on a full ROS install) and talk to them over DDS on loopback.
"""
import fcntl
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

LOCK_DIR = Path(os.environ.get('DKMPC_LOCK_DIR', '/tmp/dkmpc-domain-locks'))


@dataclass
class DomainClaim:
    domain_id: int
    lock_file: object


def claim_domain_id(first=1, last=101):
    """Claim a ROS_DOMAIN_ID no other test run on this machine holds (released at exit)."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % (last - first + 1)
    for i in range(last - first + 1):
        did = first + (start + i) % (last - first + 1)
        f = open(LOCK_DIR / f'{did}.lock', 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        f.write(str(os.getpid()))
        f.flush()
        return DomainClaim(did, f)
    raise RuntimeError(f'no free ROS_DOMAIN_ID in {first}..{last} (locks in {LOCK_DIR})')


def executable_path(pkg, exe):
    from ament_index_python.packages import get_package_prefix
    path = Path(get_package_prefix(pkg)) / 'lib' / pkg / exe
    if not path.exists():
        raise FileNotFoundError(f'{path} not found: is {pkg} built with the {exe} entry point?')
    return path


class Process:
    """A child process with its output in a log file, stopped with SIGINT then SIGKILL."""

    def __init__(self, cmd, log_path, env=None):
        self.cmd = [str(c) for c in cmd]
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'wb')
        self.popen = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                      env=env or os.environ.copy(), start_new_session=True)

    @classmethod
    def start_executable(cls, pkg, exe, args, log_dir, env=None):
        path = executable_path(pkg, exe)
        log = Path(log_dir) / f'{pkg}-{exe}-{time.monotonic_ns()}.log'
        return cls([path, *args], log, env)

    @classmethod
    def start_script(cls, script, args, log_dir, env=None):
        log = Path(log_dir) / f'{Path(script).stem}-{time.monotonic_ns()}.log'
        return cls([sys.executable, script, *args], log, env)

    @property
    def pid(self):
        return self.popen.pid

    def alive(self):
        return self.popen.poll() is None

    def output(self):
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')

    def signal(self, sig):
        if self.alive():
            os.kill(self.popen.pid, sig)

    def wait(self, timeout):
        return self.popen.wait(timeout=timeout)

    def stop(self, timeout=5.0):
        """SIGINT (what Ctrl-C sends), then SIGKILL; returns the exit code."""
        if self.alive():
            self.signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(timeout=timeout)
        self._log.close()
        return self.popen.returncode


def spin_until(node, predicate, timeout, period=0.01):
    """Spin `node` until predicate() is true; returns whether it became true in time."""
    import rclpy
    executor = rclpy.executors.SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            executor.spin_once(timeout_sec=period)
        return bool(predicate())
    finally:
        executor.remove_node(node)


def spin_for(node, seconds):
    spin_until(node, lambda: False, seconds)


def wait_for_subscribers(node, publisher, count=1, timeout=10.0):
    return spin_until(node, lambda: publisher.get_subscription_count() >= count, timeout)


def wait_for_publishers(node, topic, count=1, timeout=10.0):
    return spin_until(node, lambda: node.count_publishers(topic) >= count, timeout)
