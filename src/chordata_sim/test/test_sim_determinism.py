"""A seed makes a run repeatable bit for bit; different seeds give different noise."""
import numpy as np

from chordata_sim.plant import ChordataPlant
from chordata_sim.simulator import Simulator


def run(sim, n=120):
    rng = np.random.default_rng(11)           # the same commands for every run
    pos, stamps, press, tips = [], [], [], []
    for k in range(n):
        if k % 5 == 0:
            sim.command(rng.uniform(-5, 45, 9))
        for s in sim.advance(0.05):
            pos.append(s.position)
            stamps.append(s.stamp)
        press.append(sim.pressures_kpa())
        tips.append(sim.tip())
    return np.array(pos), np.array(stamps), np.array(press), np.array(tips)


def test_same_seed_same_run_bit_for_bit():
    a, b = run(Simulator(seed=7)), run(Simulator(seed=7))
    for x, y in zip(a, b):
        assert x.shape == y.shape and np.array_equal(x, y)


def test_reset_with_seed_repeats_the_run():
    sim = Simulator(seed=1)
    first = run(sim)
    sim.reset(1)
    again = run(sim)
    for x, y in zip(first, again):
        assert np.array_equal(x, y)
    sim.reset()                                # no seed: the noise streams go on (fresh noise)
    fresh = run(sim)
    assert np.array_equal(fresh[3], first[3])  # same physics
    assert not np.array_equal(fresh[2], first[2])


def test_different_seeds_different_noise_same_physics():
    a, b = run(Simulator(seed=1)), run(Simulator(seed=2))
    assert np.array_equal(a[3], b[3])           # the arm itself is deterministic
    assert not np.array_equal(a[2], b[2])       # pressure sensor noise differs
    common = np.intersect1d(a[1], b[1])
    ia, ib = np.searchsorted(a[1], common), np.searchsorted(b[1], common)
    d = a[0][ia] - b[0][ib]
    assert len(common) > 100
    assert np.all(np.abs(d).max(axis=1) > 0)    # every common frame has different noise
    assert np.std(d) > 2e-4                     # about sqrt(2) * 0.25 mm


def test_plant_step_low_level_api():
    plant = ChordataPlant(seed=0)
    tip = plant.step(np.r_[30.0, 0, 0, 0, 0, 0, 0, 0, 0], 3.0)
    assert plant.t == 3.0
    assert np.array_equal(tip, plant.tip())
    assert tip[0] < -0.03
    plant.reset(0)
    assert plant.t == 0.0 and np.allclose(plant.tip(), [0, 0, 0.45])
    assert np.array_equal(plant.step(np.r_[30.0, 0, 0, 0, 0, 0, 0, 0, 0], 3.0), tip)
