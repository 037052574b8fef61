"""Start installed executables as processes, as `ros2 run` would (no rclpy).

One harness for the graph tests, `evaluate --graph`, the demo and the benchmarks:
``executable_path(pkg, exe)`` finds ``lib/PKG/EXE`` through the ament index with a clear error;
``Process`` runs one with its output in a log file and stops it with SIGINT, then SIGKILL;
``loopback_env()`` is the environment every child gets (DDS on loopback, a ROS_DOMAIN_ID, the
workspace's Fast DDS profile); ``peer_env(peers)`` the one for a computer talking to other computers.
"""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path


class ExecutableNotFound(FileNotFoundError):
    pass


def executable_path(pkg, exe):
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        path = Path(get_package_prefix(pkg)) / 'lib' / pkg / exe
    except PackageNotFoundError:
        raise ExecutableNotFound(f'package {pkg} is not installed: build the workspace (./dkmpc build) '
                                 f'and source install/setup.bash') from None
    if not os.access(path, os.X_OK):
        raise ExecutableNotFound(f'{path} not found: is {pkg} built with the {exe} entry point (./dkmpc build)?')
    return path


def fastdds_profiles_file():
    """The workspace's Fast DDS XML profile (the writers' heartbeat, see dkmpc_ros/qos.py; the participants'
    announcement period), or None."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        path = Path(get_package_share_directory('dkmpc_ros')) / 'config' / 'fastdds.xml'
    except PackageNotFoundError:
        return None
    return str(path.resolve()) if path.is_file() else None   # --symlink-install: the source file


def loopback_env(domain_id=None):
    """os.environ with DDS kept on loopback and a ROS_DOMAIN_ID (the given one, the caller's, or pid-based)."""
    env = os.environ.copy()
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    for name in PEER_VARS:                    # one computer: discovery on loopback, SHM allowed
        env.pop(name, None)
    profiles = fastdds_profiles_file()
    if profiles:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = profiles
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    elif not env.get('ROS_DOMAIN_ID'):
        env['ROS_DOMAIN_ID'] = str(os.getpid() % 100 + 1)
    return env


PEER_VARS = ('ROS_STATIC_PEERS', 'FASTDDS_BUILTIN_TRANSPORTS')


def peer_env(peers, domain_id=None):
    """loopback_env() for a computer that talks to `peers` (addresses) too, as `./dkmpc env --peers` sets it:
    discovery stays LOCALHOST plus the named peers (no multicast onto the network; measured: matching in
    about 3 s), and UDPv4 only, so that nothing takes shared memory past the link (namespaces share /dev/shm)."""
    env = loopback_env(domain_id)
    env['ROS_STATIC_PEERS'] = ';'.join(peers)
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    return env


def sigint_as_ctrl_c():
    """Make SIGINT interrupt this process (and so, after exec, its children) if it arrived ignored.

    A non-interactive shell starts a background command (`cmd &`, CI runners, nohup) with SIGINT ignored,
    and exec passes an ignored signal on: every node this process starts would then ignore the SIGINT
    that stop() and `ros2 launch` send, die by SIGKILL after the timeout, and leave its DDS participant
    in the graph until its lease ran out (measured: the graph tests took 17 min instead of 10, three failed).
    Only the main thread may set a handler; elsewhere this does nothing."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)


class Process:
    """A child process with its output in a log file, stopped with SIGINT then SIGKILL."""

    def __init__(self, cmd, log_path, env=None):
        sigint_as_ctrl_c()
        self.cmd = [str(c) for c in cmd]
        self.log_path = Path(log_path)
        self._log = open(self.log_path, 'wb')
        self.popen = subprocess.Popen(self.cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                      env=env if env is not None else loopback_env(), start_new_session=True)

    @classmethod
    def start_executable(cls, pkg, exe, args, log_dir, env=None):
        log = Path(log_dir) / f'{pkg}-{exe}-{time.monotonic_ns()}.log'
        return cls([executable_path(pkg, exe), *args], log, env)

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
