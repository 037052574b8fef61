"""Step timing over a window (timing.py): stages, the tick period's jitter, missed deadlines, the level."""
import pytest

from dkmpc_controller.status import Status, StepReport
from dkmpc_controller.timing import StepTiming


def planned(step_s, **kw):
    return StepReport(Status('solved'), step_time_s=step_s, **kw)


def test_stages_jitter_and_missed_deadlines_are_counted_and_the_level_follows_them():
    t = StepTiming(0.05)
    now = 0.0
    for k in range(1000):
        now += 0.05 if k != 800 else 0.11            # one tick more than half a period late
        t.tick(now)
        t.record(planned(0.001, encode_time_s=0.0002, qp_time_s=0.0005, solve_time_s=0.0004), 0.0001)
    t.record(StepReport(Status('hold', 'no pose')))  # a hold has no stages
    level, message, values = t.summary()
    assert values['missed_deadlines'] == '1' and values['ticks'] == '1000'
    assert values['step_us'].startswith('p50 1000 p99 1000') and values['encode_us'].startswith('p50 200')
    assert values['publish_us'].startswith('p50 100')
    assert values['period_jitter_us'].endswith('max 60000')
    assert level == 0 and message == 'on time'                 # 1 in 1000 is not above 0.1 %
    t.tick(now + 0.2)                                          # a second miss: 2 in 1001
    level, message, _ = t.summary()
    assert level == 1 and '2 of 1001 ticks missed their deadline' in message


def test_a_slow_step_warns():
    t = StepTiming(0.05)
    for k in range(100):
        t.tick(0.05 * k)
        t.record(planned(0.03 if k % 10 == 0 else 0.001))   # p99 30 ms > half the 50 ms period
    level, message, _ = t.summary()
    assert level == 1 and message == 'step p99 30.0 ms > 0.5 of the period'


def test_the_mpc_step_reports_its_stages():
    import numpy as np

    from dkmpc_controller.mpc import KoopmanMPC, MPCConfig
    from dkmpc_controller.testing.fake_model import FakeKoopmanModel
    m = FakeKoopmanModel(seed=1)
    mpc = KoopmanMPC(m, MPCConfig(horizon=5, offset_free='kalman', time_limit_s=0.0))
    _, rep = mpc.step(m.denormalize_x(np.zeros(3)), m.denormalize_x(np.zeros(3)))
    stages = [rep.encode_time_s, rep.estimate_time_s, rep.target_time_s, rep.qp_time_s]
    assert all(s > 0 for s in stages) and rep.qp_time_s >= rep.solve_time_s
    assert sum(stages) == pytest.approx(rep.step_time_s, rel=0.5)
