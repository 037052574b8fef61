"""The time-alignment rule (dkmpc_model.data.alignment): its offline form (ns arrays, training) and its online
form (float seconds, the controller) pair the same command and the same pressure state."""
import numpy as np
import pytest

from dkmpc_model.data import alignment
from dkmpc_model.data.loading import align_samples

MS = 1_000_000


def test_the_command_of_an_interval_is_the_last_stamped_strictly_before_its_end():
    cmd = np.array([-10, 30, 100, 170]) * MS
    t = np.array([0, 50, 100, 150, 200]) * MS
    # (0,50): 30 | (50,100): 30, not the one stamped at 100 | (100,150): 100 | (150,200): 170
    np.testing.assert_array_equal(alignment.command_indices(cmd, t[:-1], t[1:]), [1, 1, 2, 3])
    # the older rule: the last stamped at or before t_k (the one at 100 counts for t_k = 100)
    np.testing.assert_array_equal(alignment.command_indices(cmd, t[:-1], t[1:], 'at_sample'), [0, 1, 2, 2])
    assert alignment.command_indices(cmd, [-50 * MS], [-10 * MS]) == -1       # none before the first command
    with pytest.raises(ValueError, match='unknown align rule'):
        alignment.command_indices(cmd, t[:-1], t[1:], 'nearest')


def test_a_gap_of_exactly_the_limit_joins_two_samples_and_one_ns_more_does_not():
    limit = alignment.gap_limit_ns(50 * MS)
    assert limit == 75 * MS and alignment.GAP_FACTOR == 1.5
    np.testing.assert_array_equal(alignment.joined([75 * MS, 75 * MS + 1], limit), [True, False])
    assert alignment.gap_limit_ns(50 * MS, 2.0) == 100 * MS and alignment.gap_limit_ns(50 * MS, 2.0, 0.2) == 200 * MS


def test_a_sample_pairs_with_the_last_pressure_at_or_before_it_within_the_maximum_age():
    p = np.array([0, 49, 100]) * MS
    t = np.array([-1, 0, 48, 49, 150, 151]) * MS
    # before any: none | at 0: 0 | 48: 0 | at 49: 49 | 150: 100 (50 ms old, at the limit) | 151: too old
    np.testing.assert_array_equal(alignment.pressure_indices(p, t, 50 * MS), [-1, 0, 0, 1, 2, -1])


def test_online_pressure_pairing_takes_the_newest_at_or_before_the_stamp_and_never_an_older_one():
    a, b, c = np.array([1.0]), np.array([2.0]), np.array([3.0])
    received = [(10.0, a), (10.05, b), (10.1, c)]
    assert alignment.paired_pressure(received, 10.07, 0.1) is b
    assert alignment.paired_pressure(received, 10.05 - 0.5e-6, 0.1) is b          # a float stamp's rounding
    assert alignment.paired_pressure(received, 9.99, 0.1) is None                 # none at or before it
    # the newest at or before the stamp is too old: no pressure
    assert alignment.paired_pressure(received, 10.3, 0.1) is None
    assert alignment.paired_pressure(received, 10.2, 0.1) is c
    assert alignment.pressure_max_age_s(0.05) == pytest.approx(0.075 + alignment.STAMP_TOLERANCE_S, abs=1e-15)


def test_the_latency_counts_the_commands_sent_at_or_after_the_stamp():
    sent = [0.9, 0.95, 1.0 - 2e-6, 1.0 - 0.5e-6, 1.0, 1.04]
    # 1.0 - 0.5 us is the stamp itself as floats carry it; 1.0 - 2 us was before it
    assert alignment.inputs_sent_since(sent, 1.0) == 3
    assert alignment.inputs_sent_since(sent, 1.05) == 0 and alignment.inputs_sent_since(sent, 0.0) == len(sent)


def test_the_model_steps_between_two_samples_are_the_periods_between_their_stamps():
    assert alignment.periods_between(1.0, 1.05, 0.05) == 1
    assert alignment.periods_between(1.0, 1.15 + 1e-7, 0.05) == 3          # a float stamp's rounding
    assert alignment.periods_between(1.0, 1.10 + 0.004, 0.05) == 2         # a tracker's jitter
    assert alignment.periods_between(1.0, 1.0, 0.05) == 1                  # never fewer than one step


def test_online_and_offline_forms_pair_alike_on_random_stamps():
    rng = np.random.default_rng(3)
    cmd = np.sort(rng.integers(0, 2000, 60)) * MS
    p = np.sort(rng.integers(0, 2000, 80)) * MS
    t = np.sort(rng.integers(0, 2000, 200)) * MS
    # commands before t = all sent minus those at or after it
    before = alignment.command_indices(cmd, t, t) + 1
    assert [len(cmd) - alignment.inputs_sent_since(cmd / 1e9, s / 1e9) for s in t] == before.tolist()
    idx = alignment.pressure_indices(p, t, 40 * MS)
    values = [np.array([float(i)]) for i in range(len(p))]
    online = [alignment.paired_pressure(list(zip(p / 1e9, values)), s / 1e9, 0.04 + alignment.STAMP_TOLERANCE_S) for s in t]
    assert [-1 if v is None else int(v[0]) for v in online] == idx.tolist()


def test_the_tuple_counter_counts_what_the_dataset_finds():
    """Samples with dropouts and a first command after the first samples: the counter, fed in time order,
    finds the tuples align_samples keeps."""
    rng = np.random.default_rng(0)
    periods = np.where(rng.uniform(size=300) < 0.1, 2, 1)                  # every tenth gap a dropout
    periods[:10] = 1
    t = np.cumsum(periods * 50 * MS)
    t[150:] += 26 * MS                                                      # a gap just above 1.5 periods
    first_cmd = t[4] + 10 * MS                      # the pairs ending at samples 1-4 have no command
    cmd = first_cmd + np.arange(0, 400) * 37 * MS
    counter = alignment.TupleCounter(50 * MS)
    events = sorted([(s, 'sample') for s in t] + [(c, 'command') for c in cmd], key=lambda e: (e[0], e[1] == 'sample'))
    for stamp, kind in events:
        counter.command(stamp) if kind == 'command' else counter.sample(stamp)
    segs, info = align_samples(t, np.zeros((len(t), 1)), cmd, np.zeros((len(cmd), 1)))
    assert counter.n == sum(s.n_tuples for s in segs)
    assert info['dropouts'] > 20 and info['no_command'] == 4 and 200 < counter.n < 299
