"""On sim time the mpc node ticks from /clock message by message (mpc_node.ticks_due)."""
from dkmpc_controller.mpc_node import ticks_due

MS = 1_000_000
P = 50 * MS


def run(steps):
    next_ns, ticks = None, []
    for t in steps:
        due, next_ns = ticks_due(next_ns, t, P)
        if due:
            ticks.append(t)
    return ticks


def test_one_tick_per_period_on_a_clock_that_steps_by_periods():
    steps = [1000 * MS + k * P for k in range(100)]
    assert run(steps) == steps


def test_a_finer_clock_ticks_every_period_from_the_first_step():
    assert run([1000 * MS + k * 10 * MS for k in range(26)]) == [1000 * MS + k * P for k in range(6)]


def test_a_step_over_several_periods_ticks_once_and_keeps_the_grid():
    steps = [0, P, 4 * P + 7, 5 * P, 6 * P]
    assert run(steps) == [0, P, 4 * P + 7, 5 * P, 6 * P]
    assert ticks_due(P + P, 4 * P + 7, P) == (True, 5 * P)


def test_a_clock_that_goes_back_starts_again():
    assert run([10 * P, 11 * P, 2 * P, 3 * P]) == [10 * P, 11 * P, 2 * P, 3 * P]
    assert ticks_due(12 * P, 11 * P + 1, P) == (False, 12 * P)      # just before the next: no tick
