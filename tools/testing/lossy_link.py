"""A lossy, delaying Ethernet link in userspace: what `tc netem` would do (it is not available here).

The pure core, `Direction`, decides per frame (drop or deliver at what time) and keeps the queue;
`main()` is the forwarder: it attaches to a TAP device in each of two network namespaces and moves
frames between them through two Directions (A->B, B->A).  SIGUSR1 cuts the link (every frame is
dropped, as with a pulled cable: the kernels still see carrier), SIGUSR2 restores it; SIGINT or
SIGTERM ends it with the counts as one JSON line on stdout.

    python lossy_link.py --ns-a NS --tap-a TAP --ns-b NS --tap-b TAP [--loss-ab P] [--delay-ab S] ...
"""
import heapq
import random


class Direction:
    """One direction of the link: frames offered at `now` come out `delay_s` later, in order, unless
    dropped (probability `loss`, independently per frame) or the link is down."""

    def __init__(self, loss=0.0, delay_s=0.0, seed=0):
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f'loss must be in [0, 1], not {loss}')
        if delay_s < 0.0:
            raise ValueError(f'delay_s must be >= 0, not {delay_s}')
        self.loss, self.delay_s = float(loss), float(delay_s)
        self.rng = random.Random(seed)
        self.up = True
        self.queue = []          # (due time, sequence, frame): the sequence keeps equal times in order
        self.seq = 0
        self.counts = {'offered': 0, 'lost': 0, 'cut': 0, 'delivered': 0}

    def offer(self, frame, now):
        """Take one frame; returns whether it will be delivered."""
        self.counts['offered'] += 1
        if not self.up:
            self.counts['cut'] += 1
            return False
        if self.loss and self.rng.random() < self.loss:
            self.counts['lost'] += 1
            return False
        heapq.heappush(self.queue, (now + self.delay_s, self.seq, frame))
        self.seq += 1
        return True

    def set_up(self, up):
        """Down: what is on the wire is lost too."""
        self.up = bool(up)
        if not self.up:
            self.counts['cut'] += len(self.queue)
            self.queue.clear()

    def due(self, now):
        """The frames whose time has come, in the order they were offered."""
        out = []
        while self.queue and self.queue[0][0] <= now:
            out.append(heapq.heappop(self.queue)[2])
        self.counts['delivered'] += len(out)
        return out

    def next_due(self):
        """When the next frame is due (None: nothing queued)."""
        return self.queue[0][0] if self.queue else None


# -- the forwarder (Linux, root) --------------------------------------------------------------------
TUNSETIFF = 0x400454CA
IFF_TAP, IFF_NO_PI = 0x0002, 0x1000
CLONE_NEWNET = 0x40000000


def enter_netns(name):
    """Move this (single-threaded) process into network namespace `name` (ip netns's bind mount)."""
    import ctypes
    import os
    libc = ctypes.CDLL(None, use_errno=True)
    fd = os.open(f'/var/run/netns/{name}', os.O_RDONLY)
    try:
        if libc.setns(fd, CLONE_NEWNET) != 0:
            raise OSError(ctypes.get_errno(), f'setns({name})')
    finally:
        os.close(fd)


def open_tap(ns, tap):
    """Attach to the TAP device `tap` in namespace `ns`; the descriptor stays bound to it after."""
    import fcntl
    import os
    import struct
    enter_netns(ns)
    fd = os.open('/dev/net/tun', os.O_RDWR | os.O_NONBLOCK)
    fcntl.ioctl(fd, TUNSETIFF, struct.pack('16sH', tap.encode(), IFF_TAP | IFF_NO_PI))
    return fd


def main(argv=None):
    import argparse
    import json
    import os
    import select
    import signal
    import sys
    import time
    ap = argparse.ArgumentParser(prog='lossy_link', description=__doc__.split('\n\n')[0])
    for side in ('a', 'b'):
        ap.add_argument(f'--ns-{side}', required=True, help=f'network namespace of side {side.upper()}')
        ap.add_argument(f'--tap-{side}', required=True, help='TAP device in it (created beforehand)')
    for d in ('ab', 'ba'):
        ap.add_argument(f'--loss-{d}', type=float, default=0.0, help=f'{d[0].upper()}->{d[1].upper()} loss, 0..1')
        ap.add_argument(f'--delay-{d}', type=float, default=0.0, help=f'{d[0].upper()}->{d[1].upper()} delay, s')
    ap.add_argument('--seed', type=int, default=0)
    args = ap.parse_args(argv)
    fa, fb = open_tap(args.ns_a, args.tap_a), open_tap(args.ns_b, args.tap_b)
    ab = Direction(args.loss_ab, args.delay_ab, args.seed)
    ba = Direction(args.loss_ba, args.delay_ba, args.seed + 1)
    stop = []
    signal.signal(signal.SIGUSR1, lambda *_: (ab.set_up(False), ba.set_up(False)))
    signal.signal(signal.SIGUSR2, lambda *_: (ab.set_up(True), ba.set_up(True)))
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    print('lossy_link: ready', flush=True)
    routes = ((fa, ab), (fb, ba))
    out = {id(ab): fb, id(ba): fa}
    while not stop:
        now = time.monotonic()
        waits = [t - now for t in (ab.next_due(), ba.next_due()) if t is not None]
        timeout = max(0.0, min(waits)) if waits else 0.1
        try:
            ready, _, _ = select.select([fa, fb], [], [], min(timeout, 0.1))
        except InterruptedError:
            continue
        now = time.monotonic()
        for fd, direction in routes:
            if fd in ready:
                while True:                     # drain: one wakeup may hold several frames
                    try:
                        direction.offer(os.read(fd, 65536), now)
                    except BlockingIOError:
                        break
        for direction in (ab, ba):
            for frame in direction.due(time.monotonic()):
                try:
                    os.write(out[id(direction)], frame)
                except OSError:
                    pass                        # the far device is down: the frame is lost
    print(json.dumps({'a_to_b': ab.counts, 'b_to_a': ba.counts}), flush=True)
    sys.stdout.flush()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
