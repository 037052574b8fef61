"""The in-process API of docs/python-apis.md: shapes, clamping, errors, timing of samples."""
import numpy as np
import pytest

from chordata_sim.config import ConfigError, SimConfig
from chordata_sim.simulator import Simulator, TipSample


@pytest.fixture(scope='module')
def sim():
    return Simulator(seed=0)


def test_basic_properties(sim):
    sim.reset(0)
    assert sim.n_channels == 9
    assert sim.pressure_limits_kpa == (0.0, 40.0)
    assert sim.tracker_period == pytest.approx(0.05)
    assert sim.t == 0.0
    assert sim.tip().shape == (3,)
    assert np.allclose(sim.tip(), [0.0, 0.0, 0.45], atol=1e-12)
    assert sim.pressures_kpa().shape == (9,)
    assert np.array_equal(sim.setpoints_kpa(), np.zeros(9))


def test_command_clamps_and_counts(sim):
    sim.reset(0)
    applied = sim.command([-5, 10, 50, 0, 0, 0, 0, 0, 40])
    assert np.array_equal(applied, [0, 10, 40, 0, 0, 0, 0, 0, 40])
    assert np.array_equal(sim.setpoints_kpa(), applied)
    assert sim.stats['clamped'] == 1 and sim.stats['clamped_channels'] == 2
    assert sim.stats['commands'] == 1


@pytest.mark.parametrize('bad, words', [
    ([1.0] * 8, '9 channels'),
    ([1.0] * 10, '9 channels'),
    ([1.0] * 8 + [float('nan')], 'non-finite'),
    ([float('inf')] + [1.0] * 8, 'channel(s) [0]'),
    ('abc', 'not an array of numbers'),
])
def test_bad_commands_rejected(sim, bad, words):
    sim.reset(0)
    sim.command([5.0] * 9)
    with pytest.raises(ValueError, match=words.replace('(', r'\(').replace(')', r'\)').replace('[', r'\[').replace(']', r'\]')):
        sim.command(bad)
    assert sim.stats['rejected'] == 1
    assert np.array_equal(sim.setpoints_kpa(), [5.0] * 9)   # the last good command stays


def test_samples_every_period_with_latency(sim):
    sim.reset(3)
    cfg = SimConfig()
    samples = []
    for _ in range(40):
        got = sim.advance(0.05)
        for s in got:
            assert isinstance(s, TipSample)
            assert s.available == pytest.approx(s.stamp + cfg.tracker.latency_s)
            assert sim.t - 0.05 < s.available <= sim.t + 1e-12
        samples += got
    assert sim.t == pytest.approx(2.0)
    stamps = np.array([s.stamp for s in samples])
    # frames at 0, 0.05, ... 1.95 are delivered by t = 2.0 (the one at 2.0 arrives at 2.05)
    assert set(np.round(stamps / 0.05).astype(int)) <= set(range(40))
    assert len(samples) + sim.stats['dropouts'] == 40
    assert np.all(np.diff(stamps) > 0)
    assert sim.stats['frames'] == 41


def test_tracker_stalls_deliver_frames_late_together_and_in_order_and_change_nothing_else():
    """tracker.stall_rate: a stalled frame and the next ones come late (1 to stall_max_frames periods, each
    later frame one less), all of them, in the order measured, with the same stamps, noise and dropouts
    as without stalls (their own random stream)."""
    def run(**tracker):
        cfg = SimConfig()
        for k, v in tracker.items():
            setattr(cfg.tracker, k, v)
        sim = Simulator(cfg, seed=4)
        sim.command(np.full(9, 20.0))
        got = []
        for _ in range(400):
            got += [(s, sim.t) for s in sim.advance(0.05)]
        return got, sim
    plain, _ = run()
    stalled, sim = run(stall_rate=0.3, stall_max_frames=4)
    n = min(len(plain), len(stalled)) - 5                   # the last ones may still be held back
    assert [s.stamp for s, _ in stalled[:n]] == [s.stamp for s, _ in plain[:n]]
    assert np.array_equal([s.position for s, _ in stalled[:n]], [s.position for s, _ in plain[:n]])
    late = np.array([s.available - s.stamp - 0.05 for s, _ in stalled[:n]])
    assert np.all(late > -1e-9) and np.all(late < 4 * 0.05 + 1e-9)
    assert 0.2 < np.mean(late > 1e-9) < 0.9 and np.max(late) > 3 * 0.05 - 1e-9
    arrivals = np.array([s.available for s, _ in stalled])
    assert np.all(np.diff(arrivals) >= -1e-12)              # in order (to the float rounding of a stamp)
    assert any(np.sum(np.isclose(arrivals, a)) >= 3 for a in arrivals)     # several delivered together
    assert all(s.available <= t + 1e-9 for s, t in stalled)                # never before it is due
    assert sim.tracker.stalls > 50
    again, _ = run(stall_rate=0.3, stall_max_frames=4)
    assert [s.available for s, _ in again] == [s.available for s, _ in stalled]


def test_advance_chunking_does_not_change_samples():
    a, b = Simulator(seed=5), Simulator(seed=5)
    p = np.linspace(0, 40, 9)
    a.command(p)
    b.command(p)
    sa = a.advance(1.0)
    sb = sum((b.advance(0.05) for _ in range(20)), [])
    assert [s.stamp for s in sa] == [s.stamp for s in sb]
    assert np.array_equal(np.array([s.position for s in sa]), np.array([s.position for s in sb]))
    assert np.array_equal(a.tip(), b.tip())


def test_advance_odd_durations():
    sim = Simulator(seed=0)
    sim.command([20.0] * 9)
    n = 0
    for d in (0.013, 0.0, 0.137, 0.3):
        n += len(sim.advance(d))
    assert sim.t == pytest.approx(0.45)
    with pytest.raises(ValueError, match='duration'):
        sim.advance(-1.0)


def test_static_tip_batch_matches_single(sim):
    P = np.random.default_rng(0).uniform(0, 40, (5, 9))
    batch = sim.static_tip(P)
    assert batch.shape == (5, 3)
    for p, t in zip(P, batch):
        assert np.allclose(sim.static_tip(p), t, atol=1e-9)


def test_config_yaml_roundtrip(tmp_path):
    import yaml
    path = tmp_path / 'c.yaml'
    path.write_text(yaml.safe_dump({'arm': {'payload_kg': 0.1}, 'tracker': {'rate_hz': 40.0}}))
    cfg = SimConfig.from_yaml(path)
    assert cfg.arm.payload_kg == 0.1 and cfg.tracker.rate_hz == 40.0
    assert Simulator(cfg).tracker_period == pytest.approx(0.025)
    path.write_text(yaml.safe_dump({'arm': {'payload': 0.1}}))
    with pytest.raises(ConfigError, match='arm.payload'):
        SimConfig.from_yaml(path)
    path.write_text(yaml.safe_dump({'arm': {'segment_lengths_m': [0.1, 0.2]}}))
    with pytest.raises(ConfigError, match='needs 3 values'):
        SimConfig.from_yaml(path)
    path.write_text(yaml.safe_dump({'tracker': {'dropout_rate': 2.0}}))
    with pytest.raises(ConfigError, match='tracker.dropout_rate'):
        SimConfig.from_yaml(path)


def test_shipped_yaml_holds_the_defaults():
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / 'config' / 'sim.yaml'
    assert SimConfig.from_yaml(path).to_dict() == SimConfig().to_dict()


def test_benchmark_script_runs_and_prints_the_factor():
    import subprocess
    import sys
    from pathlib import Path
    script = Path(__file__).resolve().parents[3] / 'benchmarks' / 'bench_sim.py'
    out = subprocess.run([sys.executable, str(script), '--seconds', '5', '--no-accuracy'],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    import re
    assert re.search(r'real-time factor: \d+x', out.stdout), out.stdout
    n = int(re.search(r'simulated 5 s: (\d+) tracker samples', out.stdout).group(1))
    assert 90 <= n <= 100        # 100 frames at 20 Hz, the last delivered after 5 s, a few dropped
