"""Plant 'rod' (a Cosserat rod in PyElastica) against PyElastica's own stepper and against the PCC
plant with matched parameters, within bands taken from the figures measured for the README.

The rods share the compiled kernels (numba's disk cache: the first run on a machine compiles for
about 30 s, later ones load in about 2 s); the plants are built once per module.
"""
import numpy as np
import pytest

import dkmpc_testing
from chordata_sim.config import SimConfig
from chordata_sim.simulator import Simulator

elastica = pytest.importorskip('elastica')


def matched(**arm):
    """The PCC plant's extras off (stiffening, gas spring), so both model the same arm."""
    cfg = SimConfig()
    cfg.arm.stiffening_per_rad2 = 0.0
    cfg.arm.pressure_stiffening = 0.0
    for k, v in arm.items():
        setattr(cfg.arm, k, v)
    return cfg


def one(ch, kpa=40.0):
    p = np.zeros(9)
    p[ch] = kpa
    return p


@pytest.fixture(scope='module')
def rod():
    return Simulator(matched(), seed=0, plant='rod')


@pytest.fixture(scope='module')
def pcc():
    return Simulator(matched(), seed=0)


def test_the_fused_step_is_pyelasticas_position_verlet():
    """rod_kernels.advance == BaseSystemCollection + PositionVerlet + OneEndFixedBC + GravityForces
    + AnalyticalLinearDamper, to the bit (the implicit bending damping off: PyElastica has none)."""
    from chordata_sim.rod_arm import RodArm
    cfg = SimConfig()
    ours, theirs = RodArm(cfg), RodArm(cfg)
    ours.chol, ours.m_free = np.zeros((3, 0)), np.zeros(0)
    sim, stepper = dkmpc_testing.pyelastica_stepper(theirs)
    kappa = ours.rest_curvature(np.r_[40.0, 0, 0, 0, 25.0, 0, 0, 0, 30.0])
    ours.kappa_now = kappa
    theirs.rod.rest_kappa[:] = kappa
    t = 0.0
    for _ in range(400):
        t = stepper.step(sim, t, theirs.dt)
    ours.run(400, kappa)
    moved = np.abs(ours.rod.position_collection - ours._rest_state[0]).max()
    assert moved > 1e-3
    assert np.array_equal(ours.rod.position_collection, theirs.rod.position_collection)
    assert np.array_equal(ours.rod.director_collection, theirs.rod.director_collection)


def test_rest_hangs_straight_at_the_spine_length(rod):
    rod.reset(0)
    assert np.allclose(rod.tip(), [0, 0, 0.45], atol=1e-6)
    rod.advance(1.0)
    assert np.allclose(rod.tip(), [0, 0, 0.45], atol=2e-5)
    assert np.allclose(rod.static_tip(np.zeros(9)), [0, 0, 0.45], atol=2e-5)


def test_equal_pressures_do_not_bend(rod):
    tip = rod.static_tip(np.r_[np.full(3, 40.0), np.full(3, 10.0), np.full(3, 30.0)])
    assert np.hypot(*tip[:2]) < 1e-9


@pytest.mark.parametrize('ch', [0, 4, 8])
def test_one_bellows_bends_away_from_it_as_in_pcc(rod, pcc, ch):
    a, b = rod.static_tip(one(ch, 30.0)), pcc.static_tip(one(ch, 30.0))
    ang = np.angle(np.exp(1j * (np.arctan2(a[1], a[0]) - np.arctan2(b[1], b[0]))))
    assert abs(ang) < 1e-6


@pytest.mark.parametrize('p', [one(0), one(6), np.r_[30.0, 0, 0, 0, 0, 30.0, 0, 0, 0],
                               np.r_[0, 40.0, 0, 20.0, 0, 0, 0, 0, 35.0]])
def test_statics_agree_with_pcc_within_the_measured_band(rod, pcc, p):
    """Measured: the rod's lateral reach is 2.7-3.3 % short of the PCC model's with gravity (its
    mass is distributed, not lumped at the arc middles) and within 0.2 % without."""
    a, b = rod.static_tip(p), pcc.static_tip(p)
    ra, rb = np.hypot(*a[:2]), np.hypot(*b[:2])
    assert rb > 0.01
    assert 0.955 < ra / rb < 0.985, (a, b)
    assert abs(a[2] - b[2]) < 1.5e-3


def test_statics_without_gravity_agree_closely():
    cfg = matched(gravity_mps2=0.0)
    r, c = Simulator(cfg, plant='rod'), Simulator(cfg)
    for p in (one(0), np.r_[30.0, 0, 0, 0, 0, 30.0, 0, 0, 0]):
        a, b = r.static_tip(p), c.static_tip(p)
        assert np.linalg.norm(a - b) < 0.003 * np.hypot(*b[:2]), (a, b)


def step_x(sim, p, n=600, dt=0.005):
    sim.reset(0)
    sim.command(p)
    x = []
    for _ in range(n):
        sim.advance(dt)
        x.append(sim.tip()[0])
    return np.array(x)


def test_step_response_agrees_with_pcc():
    """A 40 kPa step on channel 0 through the same pneumatics (dead time and hysteresis off):
    measured overshoot 33.4 % (rod) against 34.0 % (PCC), first peak 0.40 s against 0.375 s."""
    cfg = matched()
    cfg.pneumatics.dead_time_s = 0.0
    cfg.pneumatics.hysteresis_widths_kpa = [0.0]
    cfg.pneumatics.hysteresis_weights = [1.0]
    res = {}
    for plant in ('rod', 'pcc'):
        sim = Simulator(cfg, plant=plant)
        final = sim.static_tip(one(0))[0]
        x = step_x(sim, one(0))
        res[plant] = ((x.min() - final) / final, (np.argmin(x) + 1) * 0.005, x[-1] / final)
    (o_r, t_r, s_r), (o_p, t_p, _) = res['rod'], res['pcc']
    assert abs(o_r - o_p) < 0.03 and 0.28 < o_r < 0.38, res
    assert abs(t_r - t_p) < 0.1 * t_p, res
    assert abs(s_r - 1.0) < 0.01, res                     # settled after 3 s


def test_modes_and_damping_at_rest(rod, pcc):
    """Measured: 1.76 / 7.11 / 16.3 Hz with damping ratios 0.150 / 0.150 / 0.31 (PCC: 1.84 / 8.25
    / 23.2 Hz, 0.15 in every mode): the rod's higher modes are lower and differently damped."""
    f, z = rod.plant.mode_freqs_hz, rod.plant.mode_damping
    np.testing.assert_allclose(f[::2], [1.76, 7.11, 16.3], rtol=0.03)
    np.testing.assert_allclose(z[:4], 0.15, atol=0.01)
    assert 0.2 < z[4] < 0.4
    assert f[2] < 0.9 * pcc.plant.mode_freqs_hz[2]


def test_the_pneumatics_are_the_pcc_plants(rod, pcc):
    """Same pneumatics code, same commands: the same pressures (to rounding: the rod evaluates them
    every 5 ms, the PCC plant every 25 ms, and the closed form composes exactly)."""
    for sim in (rod, pcc):
        sim.reset(5)
    rng = np.random.default_rng(3)
    for _ in range(40):
        u = rng.uniform(-5, 45, 9)
        a, b = rod.command(u), pcc.command(u)
        assert np.array_equal(a, b)
        rod.advance(0.05)
        pcc.advance(0.05)
        np.testing.assert_allclose(rod.plant.true_pressures_kpa(), pcc.plant.true_pressures_kpa(),
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(rod.plant.effective_pressures_kpa(),
                                   pcc.plant.effective_pressures_kpa(), rtol=0, atol=1e-9)
        np.testing.assert_allclose(rod.pressures_kpa(), pcc.pressures_kpa(), rtol=0, atol=1e-9)
        assert np.array_equal(rod.setpoints_kpa(), pcc.setpoints_kpa())


def test_simulator_api_tracker_and_determinism(rod):
    def run(seed):
        rod.reset(seed)
        rng = np.random.default_rng(1)
        out = []
        for k in range(40):
            if k % 5 == 0:
                rod.command(rng.uniform(0, 40, 9))
            out += [(s.stamp, *s.position) for s in rod.advance(0.05)]
        return np.array(out)
    a, b, c = run(2), run(2), run(3)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    st = a[:, 0]
    assert np.allclose(np.diff(st) / 0.05, np.round(np.diff(st) / 0.05), atol=1e-9)
    assert len(st) >= 36                               # 40 frames, a few dropped
    assert np.ptp(a[:, 1]) > 0.01                      # it moved
    bb = rod.backbone()
    assert bb.shape == (25, 3) and np.allclose(bb[0], 0) and np.allclose(bb[-1], rod.tip())
    with pytest.raises(ValueError, match='non-finite'):
        rod.command([1.0] * 8 + [np.nan])


def test_bad_rod_settings_are_refused():
    cfg = SimConfig()
    cfg.rod.time_step_s = 3e-4                          # does not divide the 50 ms period
    with pytest.raises(ValueError, match='divide the tracker period'):
        Simulator(cfg, plant='rod')
    with pytest.raises(ValueError, match='unknown plant'):
        Simulator(plant='fem')
