"""Tracker backend: tip frames streamed over UDP by another program (no rclpy).

Datagram format (one frame per datagram, ASCII, fields separated by spaces, optional newline):

    t x y z                 marker seen: t in seconds, x y z in METRES in the camera frame
    t x y z qx qy qz qw     the same with the marker's orientation quaternion (x, y, z, w)
    t                       a frame in which the marker was not seen (a dropout)

t is on the sender's clock (the tracker node's clock.mode says how it maps to ROS time:
'device' takes it as Unix time, 'estimate' estimates the offset).  Anything else (other field
counts, non-numbers, NaN/inf, a zero quaternion, more than 512 bytes, not ASCII) is a malformed
datagram: counted in stats['malformed'] and dropped.  A datagram from a source address that is
not among allowed_sources (default: loopback only) is dropped unread and counted in
info['rejected_source'] (info['last_rejected_source'] names the sender).  Example sender:
    echo "$(date +%s.%N) 0.01 0.02 0.30" | nc -u -w0 127.0.0.1 5005
"""
import ipaddress
import math
import select
import socket
import time

import numpy as np

from chordata_driver.tracker_core import Frame, TrackerBackend

MAX_DATAGRAM = 512


def format_datagram(t, position_m=None, quaternion_xyzw=None) -> bytes:
    """The datagram for one frame (position None: marker not seen)."""
    fields = [t]
    if position_m is not None:
        fields += list(position_m)
        if quaternion_xyzw is not None:
            fields += list(quaternion_xyzw)
    return (' '.join(repr(float(v)) for v in fields) + '\n').encode('ascii')


def parse_datagram(data: bytes) -> Frame:
    """bytes -> Frame; ValueError saying what is wrong."""
    if len(data) > MAX_DATAGRAM:
        raise ValueError(f'{len(data)} bytes, more than {MAX_DATAGRAM}')
    try:
        fields = data.decode('ascii').split()
    except UnicodeDecodeError:
        raise ValueError('not ASCII') from None
    if len(fields) not in (1, 4, 8):
        raise ValueError(f'{len(fields)} fields; expected 1 (t), 4 (t x y z) or 8 (t x y z qx qy qz qw)')
    try:
        v = [float(f) for f in fields]
    except ValueError:
        raise ValueError(f'not a number in {fields}') from None
    if not all(math.isfinite(x) for x in v):
        raise ValueError(f'non-finite value in {fields}')
    if len(v) == 1:
        return Frame(v[0], False)
    q = None
    if len(v) == 8:
        q = np.array(v[4:])
        if np.linalg.norm(q) < 1e-6:
            raise ValueError('zero quaternion')
    return Frame(v[0], True, np.array(v[1:4]) * 1000.0, q)


def source_networks(allowed):
    """['127.0.0.1', '192.168.1.0/24'] -> ip networks; ValueError naming a bad entry."""
    nets = []
    for a in allowed:
        try:
            nets.append(ipaddress.ip_network(a.strip(), strict=False))
        except ValueError:
            raise ValueError(f'udp.allowed_sources: {a!r} is not an IP address or network '
                             '(e.g. 127.0.0.1, 192.168.1.20, 192.168.1.0/24)') from None
    if not nets:
        raise ValueError('udp.allowed_sources is empty: no datagram would be accepted')
    return nets


class UdpTrackerBackend(TrackerBackend):
    def __init__(self, host='127.0.0.1', port=5005, allowed_sources=('127.0.0.1',)):
        super().__init__()
        if not 0 <= int(port) <= 65535:
            raise ValueError(f'udp.port must be 0..65535, got {port}')
        self.host, self.port = host, int(port)
        self.allowed = source_networks(allowed_sources)
        self._sock = None
        self.stats = dict(datagrams=0, malformed=0)
        self.info = dict(rejected_source=0, last_rejected_source='', allowed_sources=', '.join(map(str, self.allowed)))
        self.last_error = ''

    def open(self):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((self.host, self.port))
        except OSError as e:
            s.close()
            raise OSError(f'udp backend: cannot bind {self.host}:{self.port}: {e}') from e
        s.setblocking(False)
        self._sock = s
        self.port = s.getsockname()[1]

    def read_frame(self, timeout_s):
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            r, _, _ = select.select([self._sock], [], [], max(0.0, remaining))
            if not r:
                return None
            try:
                data, (addr, *_) = self._sock.recvfrom(MAX_DATAGRAM + 1)
            except BlockingIOError:
                continue
            self.stats['datagrams'] += 1
            if not self.accepts(addr):
                self.info['rejected_source'] += 1
                self.info['last_rejected_source'] = addr
                continue
            try:
                return parse_datagram(data)
            except ValueError as e:
                self.stats['malformed'] += 1
                self.last_error = f'malformed datagram: {e}'

    def accepts(self, addr):
        try:
            ip = ipaddress.ip_address(addr)
        except ValueError:
            return False
        return any(ip in net for net in self.allowed)

    def close(self):
        if self._sock is not None:
            self._sock.close()
            self._sock = None
