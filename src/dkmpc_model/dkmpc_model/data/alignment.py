"""The time-alignment rule: which command and which pressure state go with a tip sample.  No ROS imports.

Training (dataset.align_samples), the simulator's collector (collect_sim, through TupleCounter) and the
controller (dkmpc_controller.control_loop: latency counting and pressure pairing) all pair by these
functions, so the state the controller builds online is the one the model was trained on.

By header stamps, in integer nanoseconds offline (exact), in float seconds online (within
STAMP_TOLERANCE_S: a ROS time as a float carries about 0.2 us of rounding):
    x_k   = the tip at tracker sample k (stamp t_k = measurement time);
    u_k   = the LAST command whose stamp is strictly before t_{k+1}, i.e. the command in effect at
            the end of the interval (t_k, t_{k+1}) and thus the newest input the plant saw before
            x_{k+1} was measured (``align='before_next'``);
    x_k+1 = the next tracker sample.
Why: in closed loop the controller receives x_k at t_k + latency, solves, and publishes its
command u_k at once; with latency + solve time shorter than the tracker period that command is
stamped inside (t_k, t_{k+1}), so this rule pairs x_k with exactly the command the controller
decides from x_k, and the model's x_{k+1} = f(x_k, u_k) is the relation the MPC uses.  (The
rule "last command stamped <= t_k" would pair x_k with the command decided from x_{k-1}: the
model would then learn an input the controller can no longer change.)  ``align='at_sample'``
selects that older rule for comparison.
Online the same rule reads: the commands sent at or after a sample's stamp are not yet in its
state (inputs_sent_since counts them: the latency the MPC predicts over).

Dropouts: a gap between consecutive sample stamps above GAP_FACTOR (1.5) times the median period
is a dropout; the pair across it is dropped, never interpolated.  A pair with no command stamped
before t_{k+1} is dropped too.

Measured pressures: each tip sample k is paired with the LAST pressure state whose stamp is at or
before t_k (the pressures when the tip was measured, what a controller holding that pose has too),
if it is at most GAP_FACTOR tip periods older; a sample without one is treated as a dropout.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

ALIGN_RULES = ('before_next', 'at_sample')
GAP_FACTOR = 1.5            # a gap above this many median periods is a dropout; the pressures' maximum age
STAMP_TOLERANCE_S = 1e-6    # float-second stamps this close count as equal
# the pairing in words, as the model file records it
PRESSURE_PAIRING = (f'last pressure state stamped at or before the tip sample, at most {GAP_FACTOR:g} '
                    'tip periods older')


def check_rule(align: str) -> None:
    if align not in ALIGN_RULES:
        raise ValueError(f"unknown align rule '{align}': choose one of {', '.join(ALIGN_RULES)}")


def gap_limit_ns(period_ns: float, gap_factor: float = GAP_FACTOR, max_gap_s: float | None = None) -> float:
    """The largest gap between two samples that still joins them (ns): max_gap_s, else gap_factor periods."""
    return max_gap_s * 1e9 if max_gap_s is not None else gap_factor * period_ns


def joined(gap_ns: ArrayLike, limit_ns: float) -> NDArray[np.bool_]:
    """Whether consecutive samples this far apart form a pair (a gap of exactly the limit does)."""
    return np.asarray(gap_ns) <= limit_ns


def command_indices(cmd_ns: ArrayLike, t_k: ArrayLike, t_next: ArrayLike,
                    align: str = 'before_next') -> NDArray[np.intp]:
    """The index into the sorted command stamps cmd_ns of the command of each interval (t_k, t_next),
    -1 where no command qualifies: the last stamped strictly before t_next (before_next), or at or
    before t_k (at_sample)."""
    check_rule(align)
    when = t_next if align == 'before_next' else t_k
    side: Literal['left', 'right'] = 'left' if align == 'before_next' else 'right'    # < t_{k+1} | <= t_k
    return np.searchsorted(np.asarray(cmd_ns), np.asarray(when), side=side) - 1


def pressure_indices(p_ns: ArrayLike, tip_ns: ArrayLike, max_age_ns: float) -> NDArray[np.intp]:
    """The index into the sorted pressure stamps p_ns paired with each sample stamp: the last at or
    before it, -1 where there is none or it is more than max_age_ns older."""
    p_ns, tip_ns = np.asarray(p_ns), np.asarray(tip_ns)
    idx = np.searchsorted(p_ns, tip_ns, side='right') - 1       # last stamp <= t_k
    has = idx >= 0
    has[has] = (tip_ns[has] - p_ns[idx[has]]) <= max_age_ns
    return np.where(has, idx, -1)


def pressure_max_age_s(period_s: float) -> float:
    """The oldest pressure state (s) that still pairs with a sample online: GAP_FACTOR tip periods."""
    return GAP_FACTOR * float(period_s) + STAMP_TOLERANCE_S


def inputs_sent_since(sent_s: Iterable[float], stamp_s: float) -> int:
    """How many of the commands sent (times in s) were sent at or after a sample stamped stamp_s:
    they are not part of its state (the latency the controller predicts over)."""
    return sum(1 for t in sent_s if t >= stamp_s - STAMP_TOLERANCE_S)


def periods_between(stamp_prev_s: float, stamp_s: float, period_s: float) -> int:
    """The model steps from a sample stamped stamp_prev_s to one stamped stamp_s (at least 1): the
    tracker periods between them, which the controller's estimator predicts over (one step per period,
    as training's tuples are; ticks without a new sample do not count)."""
    return max(1, round((stamp_s - stamp_prev_s) / period_s))


def paired_pressure(pressures: Sequence[tuple[Any, ...]], stamp_s: float,
                    max_age_s: float) -> NDArray[np.float64] | None:
    """The pressures paired with a sample stamped stamp_s, or None: of (stamp_s, pressures, ...) in the
    order received, the newest received stamped at or before the sample, if at most max_age_s older."""
    for st, p, *_ in reversed(pressures):
        if st <= stamp_s + STAMP_TOLERANCE_S:
            return p if stamp_s - st <= max_age_s else None
    return None


class TupleCounter:
    """Counts the tuples dataset.load_bags will find, as samples and commands arrive in time order
    (stamps in ns): a pair of samples within the gap limit with a command before the later one."""

    def __init__(self, period_ns: float, gap_factor: float = GAP_FACTOR, align: str = 'before_next') -> None:
        check_rule(align)
        self.limit = gap_limit_ns(period_ns, gap_factor)
        self.align = align
        self.prev: int | None = None
        self.first_cmd: int | None = None
        self.n = 0

    def command(self, stamp_ns: int) -> None:
        if self.first_cmd is None:
            self.first_cmd = stamp_ns

    def sample(self, stamp_ns: int) -> None:
        if (self.prev is not None and self.first_cmd is not None and joined(stamp_ns - self.prev, self.limit)
                and command_indices([self.first_cmd], self.prev, stamp_ns, self.align) >= 0):
            self.n += 1
        self.prev = stamp_ns
