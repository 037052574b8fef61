"""Two "computers" on one machine: network namespaces joined by a veth or by a lossy userspace link.

    pair = HostPair.create('s1', link='tap', loss=0.02, delay_s=0.005, log_dir=tmp)
    pair.robot.start('chordata_sim', 'sim')            # runs inside the robot namespace
    pair.control.start('dkmpc_controller', 'mpc', ...)
    pair.cut(); pair.restore()
    pair.close()                                       # processes ended, namespaces deleted

Each side has one address on 10.203.0.0/24 (robot .1, control .2; each pair is its own isolated
pair of namespaces, so pairs may reuse them) and the environment `./dkmpc env --peers OTHER` gives
(dkmpc_ros.processes.peer_env): discovery on loopback plus the other side, UDPv4 only, so shared
memory (namespaces share /dev/shm) never carries data past the link.  Nothing is routed anywhere
else: a namespace holds only `lo` and its end of the link.  Needs root (skip_reason() says why not).
"""
import atexit
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROBOT_ADDR, CONTROL_ADDR = '10.203.0.1', '10.203.0.2'
PREFIX = 24
LOSSY_LINK = Path(__file__).with_name('lossy_link.py')
_live = set()          # namespaces this process made and has not deleted yet (deleted at exit too)


def ip(*args, check=True):
    r = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=30)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip() or r.returncode}")
    return r


def skip_reason():
    """Why namespaces cannot be made here (None: they can)."""
    if sys.platform != 'linux':
        return 'network namespaces need Linux'
    if os.geteuid() != 0:
        return 'network namespaces need root (ip netns add); run the tests as root'
    probe = f'dkprobe{os.getpid()}'
    r = ip('netns', 'add', probe, check=False)
    if r.returncode != 0:
        return f'ip netns add failed: {r.stderr.strip()}'
    ip('netns', 'del', probe, check=False)
    if not os.access('/dev/net/tun', os.R_OK | os.W_OK):
        return '/dev/net/tun is not usable (the lossy link needs TAP devices)'
    return None


def _delete_namespaces():
    for ns in list(_live):
        ip('netns', 'del', ns, check=False)
        _live.discard(ns)


atexit.register(_delete_namespaces)


class Host:
    """One side: its namespace (None: this machine's own loopback), its address and environment."""

    def __init__(self, name, ns, addr, env, log_dir):
        self.name, self.ns, self.addr, self.env, self.log_dir = name, ns, addr, env, Path(log_dir)
        self.procs = []

    def start(self, pkg, exe, *args):
        from dkmpc_ros.processes import Process, executable_path
        cmd = [executable_path(pkg, exe), *args]
        if self.ns:
            cmd = ['ip', 'netns', 'exec', self.ns, *cmd]     # execs the node: its pid is the node's
        log = self.log_dir / f'{self.name}-{pkg}-{exe}-{time.monotonic_ns()}.log'
        p = Process(cmd, log, self.env)
        self.procs.append(p)
        return p

    def stop_all(self):
        for p in reversed(self.procs):
            p.stop()
        self.procs = []


class HostPair:
    """A robot host and a control host joined by a link: 'veth' (a cable) or 'tap' (lossy_link.py
    between a TAP device on each side: loss and delay per direction, cut and restore)."""

    def __init__(self, tag, log_dir):
        self.tag = f'{os.getpid()}{tag}'[-8:]                # unique per session; ifnames <= 15 chars
        self.log_dir = Path(log_dir)
        self.ns_robot, self.ns_control = f'dkr{self.tag}', f'dkc{self.tag}'
        self.link, self.forwarder, self.robot, self.control = None, None, None, None

    @classmethod
    def create(cls, tag, log_dir, link='veth', loss=0.0, delay_s=0.0, loss_back=None, delay_back=None,
               domain_id=None, seed=0):
        """loss/delay_s: robot -> control; loss_back/delay_back: control -> robot (default: the same)."""
        from dkmpc_ros.processes import peer_env
        pair = cls(tag, log_dir)
        try:
            pair._make_namespaces()
            if link == 'veth':
                pair._make_veth()
            elif link == 'tap':
                pair._make_tap(loss, delay_s, loss if loss_back is None else loss_back,
                               delay_s if delay_back is None else delay_back, seed)
            else:
                raise ValueError(f"link must be 'veth' or 'tap', not {link!r}")
            pair.link = link
            pair.wait_carrier()
            pair.robot = Host('robot', pair.ns_robot, ROBOT_ADDR, peer_env([CONTROL_ADDR], domain_id), log_dir)
            pair.control = Host('control', pair.ns_control, CONTROL_ADDR, peer_env([ROBOT_ADDR], domain_id),
                                log_dir)
        except BaseException:
            pair.close()
            raise
        return pair

    def _make_namespaces(self):
        for ns in (self.ns_robot, self.ns_control):
            ip('netns', 'add', ns)
            _live.add(ns)
            ip('-n', ns, 'link', 'set', 'lo', 'up')

    def _address(self, dev_robot, dev_control):
        for ns, dev, addr in ((self.ns_robot, dev_robot, ROBOT_ADDR), (self.ns_control, dev_control, CONTROL_ADDR)):
            ip('-n', ns, 'addr', 'add', f'{addr}/{PREFIX}', 'dev', dev)
            ip('-n', ns, 'link', 'set', dev, 'up')
        self.dev_robot, self.dev_control = dev_robot, dev_control

    def _make_veth(self):
        # created in the robot namespace with its peer in the control one: never in this machine's own
        ip('-n', self.ns_robot, 'link', 'add', 'veth0', 'type', 'veth', 'peer', 'name', 'veth0',
           'netns', self.ns_control)
        self._address('veth0', 'veth0')

    def _make_tap(self, loss_rc, delay_rc, loss_cr, delay_cr, seed):
        from dkmpc_ros.processes import Process
        for ns in (self.ns_robot, self.ns_control):
            ip('-n', ns, 'tuntap', 'add', 'dev', 'tap0', 'mode', 'tap')
        self._address('tap0', 'tap0')
        log = self.log_dir / f'lossy_link-{self.tag}.log'
        self.forwarder = Process([sys.executable, LOSSY_LINK, '--ns-a', self.ns_robot, '--tap-a', 'tap0',
                                  '--ns-b', self.ns_control, '--tap-b', 'tap0', '--loss-ab', loss_rc,
                                  '--delay-ab', delay_rc, '--loss-ba', loss_cr, '--delay-ba', delay_cr,
                                  '--seed', seed], log, dict(os.environ))
        deadline = time.monotonic() + 10
        while 'lossy_link: ready' not in self.forwarder.output():
            if not self.forwarder.alive() or time.monotonic() > deadline:
                raise RuntimeError(f'lossy_link did not start:\n{self.forwarder.output()}')
            time.sleep(0.05)

    def wait_carrier(self, timeout=10.0):
        """Until both ends have carrier: a Fast DDS participant started before that never announces
        the link's address (measured: a veth pair never matched when the nodes started at once)."""
        deadline = time.monotonic() + timeout
        for ns, dev in ((self.ns_robot, self.dev_robot), (self.ns_control, self.dev_control)):
            while True:
                flags = ip('-n', ns, '-o', 'link', 'show', 'dev', dev).stdout.split('>')[0]
                if 'LOWER_UP' in flags and 'NO-CARRIER' not in flags:
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(f'{ns}/{dev}: no carrier after {timeout} s')
                time.sleep(0.02)

    def cut(self):
        """Pull the cable: nothing crosses until restore()."""
        if self.link == 'tap':
            self.forwarder.signal(signal.SIGUSR1)
        else:
            ip('-n', self.ns_robot, 'link', 'set', self.dev_robot, 'down')

    def restore(self):
        if self.link == 'tap':
            self.forwarder.signal(signal.SIGUSR2)
        else:
            ip('-n', self.ns_robot, 'link', 'set', self.dev_robot, 'up')

    def link_counts(self):
        """The forwarder's counts (after close(); tap only): {'a_to_b': {...}, 'b_to_a': {...}}."""
        import json
        for line in reversed(self.forwarder.output().splitlines()):
            if line.startswith('{'):
                return json.loads(line)
        return None

    def close(self):
        """Every process ended, then the namespaces deleted (what a process still held is gone with them)."""
        for host in (self.control, self.robot):
            if host is not None:
                host.stop_all()
        if self.forwarder is not None:
            self.forwarder.stop()
        for ns in (self.ns_control, self.ns_robot):
            if ns in _live:
                ip('netns', 'del', ns, check=False)
                _live.discard(ns)


def local_host(log_dir, domain_id=None):
    """This machine's own loopback, as one computer runs the graph (the baseline of a two-host run)."""
    from dkmpc_ros.processes import loopback_env
    return Host('local', None, '127.0.0.1', loopback_env(domain_id), log_dir)
