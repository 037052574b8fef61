"""Progress for people at a terminal, plain lines for log files (no rclpy, no torch).

A tqdm bar redraws itself with carriage returns: thousands of them in `./dkmpc demo > log 2>&1`.
So a bar is drawn only when its stream is a terminal; otherwise `bar` prints one line at each
tenth of the way and one at the end (the epoch lines of training are logged anyway).
"""
import sys
import time


def interactive(stream=None) -> bool:
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):        # no isatty, or a closed stream
        return False


class Lines:
    """tqdm's update/close/set_postfix, as a line at every `step` fraction of total."""

    def __init__(self, total, desc, unit, stream, step=0.1):
        self.total, self.desc, self.unit, self.stream = int(total), desc, unit, stream
        self.n, self.next_at, self.step = 0, max(int(total * step), 1), max(int(total * step), 1)
        self.t0 = time.monotonic()
        self.closed = False

    def _line(self):
        pct = 100.0 * self.n / self.total if self.total else 100.0
        print(f'{self.desc}: {self.n}/{self.total} {self.unit}s ({pct:.0f} %, {time.monotonic() - self.t0:.1f} s)',
              file=self.stream, flush=True)

    def update(self, k=1):
        self.n += k
        if self.n >= self.next_at and self.n < self.total:
            self._line()
            while self.next_at <= self.n:
                self.next_at += self.step

    def set_postfix(self, *a, **kw):
        pass

    def close(self):
        if not self.closed:
            self.closed = True
            self._line()


class _Off:
    def update(self, k=1):
        pass

    def set_postfix(self, *a, **kw):
        pass

    def close(self):
        pass


def bar(total, desc, unit='it', enabled=True, stream=None, **tqdm_kw):
    """A tqdm bar on a terminal; a few plain lines elsewhere; nothing when not enabled."""
    stream = sys.stderr if stream is None else stream
    if not enabled:
        return _Off()
    if interactive(stream):
        from tqdm import tqdm
        return tqdm(total=int(total), desc=desc, unit=unit, file=stream, **tqdm_kw)
    return Lines(total, desc, unit, stream)


def iterate(iterable, enabled=True, stream=None, **tqdm_kw):
    """tqdm over an iterable on a terminal only; elsewhere the iterable itself (the caller logs lines)."""
    stream = sys.stderr if stream is None else stream
    if not enabled or not interactive(stream):
        return iterable
    from tqdm import tqdm
    return tqdm(iterable, file=stream, **tqdm_kw)
