"""The random excitation schedule (pure)."""
import numpy as np
import pytest

from dkmpc_model.data.excitation import Excitation, ExcitationConfig, ExcitationError


def sample(exc, t_end=60.0, dt=0.01):
    ts = np.arange(0.0, t_end, dt)
    return ts, np.array([exc.value(t) for t in ts])


def test_levels_stay_in_per_channel_bounds_and_cover_them():
    lo, hi = [0, 5, 10], [40, 10, 12]
    exc = Excitation(ExcitationConfig(n_channels=3, lower_kpa=lo, upper_kpa=hi, seed=1))
    _, v = sample(exc, 300.0, 0.05)
    assert (v >= np.array(lo)).all() and (v <= np.array(hi)).all()
    span = v.max(axis=0) - v.min(axis=0)
    assert (span > 0.8 * (np.array(hi) - np.array(lo))).all()      # the whole range is used


def test_levels_are_held_for_random_durations_within_limits():
    exc = Excitation(ExcitationConfig(n_channels=4, hold_min_s=0.5, hold_max_s=1.5, seed=2))
    for ch in range(4):
        holds = np.diff(exc.switch_times(ch, until=200.0))
        assert holds.min() >= 0.5 and holds.max() <= 1.5
        assert holds.std() > 0.2                                    # random, not fixed
    ts, v = sample(exc, 20.0, 0.01)
    changes = np.flatnonzero(np.diff(v[:, 0]) != 0)
    switch = exc.switch_times(0, 20.0)
    # in step mode the value changes exactly at the switch times, nowhere else
    assert np.allclose(ts[changes + 1], switch[(switch > 0) & (switch < ts[-1])], atol=0.011)


def test_same_seed_same_schedule_any_query_order():
    a = Excitation(ExcitationConfig(seed=5))
    b = Excitation(ExcitationConfig(seed=5))
    ts = np.linspace(0, 100, 501)
    late_first = [b.value(t) for t in ts[::-1]][::-1]                 # asked backwards
    np.testing.assert_array_equal([a.value(t) for t in ts], late_first)
    c = Excitation(ExcitationConfig(seed=6))
    assert not np.array_equal(a.value(10.0), c.value(10.0))


def test_independent_channels_switch_apart_and_together_when_asked():
    ind = Excitation(ExcitationConfig(n_channels=3, seed=0))
    assert not np.allclose(ind.switch_times(0, 30.0)[:5], ind.switch_times(1, 30.0)[:5])
    tog = Excitation(ExcitationConfig(n_channels=3, independent=False, seed=0))
    _, v = sample(tog, 30.0, 0.01)
    ch = [set(np.flatnonzero(np.diff(v[:, i]) != 0)) for i in range(3)]
    assert ch[0] == ch[1] == ch[2] and len(ch[0]) > 10


@pytest.mark.parametrize('mode', ['ramp', 'smooth'])
def test_ramps_and_smoothing_are_continuous(mode):
    exc = Excitation(ExcitationConfig(n_channels=2, mode=mode, transition_s=0.4, hold_min_s=0.5, seed=3))
    _, v = sample(exc, 10.0, 0.001)
    # largest jump in 1 ms: at most 40 kPa over 0.4 s (ramp) or pi/2 times that (smooth), plus slack
    assert np.abs(np.diff(v, axis=0)).max() < 40 / 0.4 * 0.001 * 1.6 + 1e-9
    step = Excitation(ExcitationConfig(n_channels=2, hold_min_s=0.5, seed=3))
    _, vs = sample(step, 10.0, 0.001)
    assert np.abs(np.diff(vs, axis=0)).max() > 1.0                    # steps jump
    # after the transition the level is the step schedule's level
    t_sw = exc.switch_times(0, 30.0)[3]
    np.testing.assert_allclose(exc.value(t_sw + 0.45)[0], step.value(t_sw + 0.45)[0])


def test_run_length_and_final_pressure():
    assert Excitation(ExcitationConfig(duration_s=3.0, rate_hz=20.0)).n_commands() == 60
    assert Excitation(ExcitationConfig(duration_s=3.0, count=7)).n_commands() == 7
    assert Excitation(ExcitationConfig(duration_s=0.0, count=0)).n_commands() is None
    exc = Excitation(ExcitationConfig(n_channels=3, final_kpa=[5.0], lower_kpa=[0.0], upper_kpa=[40.0]))
    np.testing.assert_array_equal(exc.final(), [5.0, 5.0, 5.0])
    exc = Excitation(ExcitationConfig(n_channels=2, final_kpa=[-3.0, 50.0]))
    np.testing.assert_array_equal(exc.final(), [0.0, 40.0])           # clamped to the bounds
    np.testing.assert_array_equal(exc.command(4), exc.value(0.2))


@pytest.mark.parametrize('bad, match', [
    (dict(lower_kpa=[10.0], upper_kpa=[5.0]), 'upper_kpa must be >= lower_kpa'),
    (dict(n_channels=3, lower_kpa=[0.0, 1.0]), 'lower_kpa has 2 values; give 1 or n_channels=3'),
    (dict(hold_min_s=2.0, hold_max_s=1.0), 'hold_min_s <= hold_max_s'),
    (dict(mode='sine'), 'mode must be one of'),
    (dict(mode='ramp', transition_s=1.0, hold_min_s=0.5), 'transition_s must be in'),
    (dict(rate_hz=0.0), 'rate_hz must be > 0'),
    (dict(upper_kpa=[float('nan')]), 'must be finite'),
    (dict(signal='chirp'), 'signal must be one of'),
    (dict(multiscale_min_s=3.0, multiscale_max_s=1.0), 'multiscale_min_s <= multiscale_max_s'),
    (dict(signal='mix', mode='ramp', transition_s=0.2, hold_min_s=0.3, multiscale_min_s=0.1),
     'transition_s must be <= multiscale_min_s'),
    (dict(multisine_f_max_hz=10.0, rate_hz=20.0), 'multisine_f_max_hz < rate_hz / 2'),
])
def test_bad_settings_are_named(bad, match):
    with pytest.raises(ExcitationError, match=match):
        Excitation(ExcitationConfig(**bad))


def test_unknown_setting_is_named():
    with pytest.raises(ExcitationError, match=r"unknown parameter 'holdmax' \(did you mean hold_max_s\?\)"):
        ExcitationConfig.from_dict({'holdmax': 3})


def test_multiscale_holds_spread_over_time_scales_within_limits():
    exc = Excitation(ExcitationConfig(signal='multiscale', multiscale_min_s=0.1, multiscale_max_s=5.0, seed=4))
    holds = np.diff(exc.switch_times(0, until=3000.0))
    assert holds.min() >= 0.1 and holds.max() <= 5.0
    # log-uniform: each decade of [0.1, 5] s gets its share of the holds (uniform would give
    # [0.1, 0.5] s only 8 % of them)
    short, long = (holds < 0.5).mean(), (holds > 1.0).mean()
    assert 0.35 < short < 0.47 and 0.35 < long < 0.47
    random = np.diff(Excitation(ExcitationConfig(seed=4)).switch_times(0, until=3000.0))
    assert random.min() >= 0.3 and random.max() <= 2.0


def test_multisine_is_smooth_within_bounds_and_carries_its_tones():
    lo, hi = [0.0, 10.0], [40.0, 20.0]
    exc = Excitation(ExcitationConfig(signal='multisine', n_channels=2, lower_kpa=lo, upper_kpa=hi,
                                      multisine_f_min_hz=0.1, multisine_f_max_hz=1.0, multisine_tones=4, seed=1))
    ts, v = sample(exc, 200.0, 0.05)
    assert (v >= np.array(lo)).all() and (v <= np.array(hi)).all()
    assert np.allclose(v.mean(axis=0), [20.0, 15.0], atol=1.0)      # centred in each channel's range
    assert (v.std(axis=0) > 0.35 * 0.5 * (np.array(hi) - np.array(lo))).all()
    # no steps: the largest change in 50 ms is bounded by the tones' slopes
    assert np.abs(np.diff(v[:, 0])).max() < 20.0 * 2 * np.pi * 1.0 * 0.05
    spectrum = np.abs(np.fft.rfft(v[:, 0] - v[:, 0].mean()))
    freqs = np.fft.rfftfreq(len(ts), 0.05)
    peaks = sorted(freqs[np.argsort(spectrum)[-4:]])
    np.testing.assert_allclose(peaks, np.geomspace(0.1, 1.0, 4), atol=0.01)
    other = Excitation(ExcitationConfig(signal='multisine', n_channels=2, lower_kpa=lo, upper_kpa=hi, seed=2))
    assert not np.allclose(other.value(3.0), exc.value(3.0))          # the phases follow the seed


def test_mix_alternates_multiscale_levels_and_multisine():
    kw = dict(n_channels=3, mix_period_s=10.0, seed=7)
    mix = Excitation(ExcitationConfig(signal='mix', **kw))
    levels = Excitation(ExcitationConfig(signal='multiscale', **kw))
    sine = Excitation(ExcitationConfig(signal='multisine', **kw))
    for t in (0.0, 4.2, 9.9, 20.5, 43.3):
        np.testing.assert_array_equal(mix.value(t), levels.value(t))
    for t in (10.0, 15.5, 33.3, 39.9):
        np.testing.assert_array_equal(mix.value(t), sine.value(t))
