"""Physics sanity of the simulator core, each asserting numbers."""
import numpy as np
import pytest

from chordata_sim import workspace
from chordata_sim.config import SimConfig
from chordata_sim.numerics import step_error_m
from chordata_sim.simulator import Simulator

L_TOTAL = 0.45


def make(seed=0, **arm):
    cfg = SimConfig()
    for k, v in arm.items():
        setattr(cfg.arm, k, v)
    return Simulator(cfg, seed=seed)


def one_channel(ch, kpa):
    p = np.zeros(9)
    p[ch] = kpa
    return p


@pytest.fixture(scope='module')
def sim():
    return Simulator(seed=0)


def test_rest_pose_hanging_straight(sim):
    sim.reset(0)
    sim.advance(2.0)
    assert np.allclose(sim.tip(), [0, 0, L_TOTAL], atol=1e-12)
    assert np.allclose(sim.static_tip(np.zeros(9)), [0, 0, L_TOTAL], atol=1e-12)


def test_rest_pose_sags_under_gravity_when_tilted():
    s = make(mount_tilt_deg=45.0)
    rest = s.static_tip(np.zeros(9))
    # gravity has a +y component: the arm sags that way, 81 mm at 45 degrees (README)
    assert rest[0] == pytest.approx(0.0, abs=1e-9)
    assert rest[1] == pytest.approx(0.0814, abs=0.001)
    assert np.linalg.norm(rest) < L_TOTAL          # inextensible backbone, bent: chord < length
    s.advance(6.0)                                 # starts at the rest pose, stays there
    assert np.linalg.norm(s.tip() - rest) < 1e-6


def test_equal_pressure_does_not_bend(sim):
    for p in (np.full(9, 25.0), np.r_[np.full(3, 40.0), np.full(3, 10.0), np.full(3, 30.0)]):
        sim.reset(0)
        sim.command(p)
        sim.advance(3.0)
        assert np.hypot(*sim.tip()[:2]) < 1e-9
        assert np.hypot(*sim.static_tip(p)[:2]) < 1e-9


@pytest.mark.parametrize('seg', [0, 1, 2])
@pytest.mark.parametrize('bellows', [0, 1, 2])
def test_one_bellows_bends_the_segment_away_from_it(sim, seg, bellows):
    ch = 3 * seg + bellows
    q = sim.plant.static_q(one_channel(ch, 30.0))
    w = q.reshape(3, 2)
    theta = np.hypot(w[:, 0], w[:, 1])
    assert theta[seg] > 0.1                                   # rad: that segment bends ...
    assert np.all(theta[np.arange(3) != seg] < 0.5 * theta[seg])   # ... the others less (coupling)
    # end-platform displacement of the segment, in its base frame: b * (w_y, -w_x)
    direction = np.arctan2(-w[seg, 0], w[seg, 1])
    psi = np.deg2rad(SimConfig().arm.bellows_phase_deg[seg]) + bellows * 2 * np.pi / 3
    away = np.angle(np.exp(1j * (direction - psi - np.pi)))
    assert abs(away) < 1e-6
    tip = sim.static_tip(one_channel(ch, 30.0))
    tip_dir = np.arctan2(tip[1], tip[0])
    assert abs(np.angle(np.exp(1j * (tip_dir - psi - np.pi)))) < 1e-6
    assert np.hypot(*tip[:2]) > 0.01


def test_segments_couple_through_gravity(sim):
    q = sim.plant.static_q(one_channel(0, 40.0)).reshape(3, 2)
    # pressurising the base segment only: the distal segments bend back under gravity
    assert np.hypot(*q[1]) > 0.01 and np.hypot(*q[2]) > 0.002
    # and the statics are not additive (nonlinear)
    a, b = one_channel(0, 40.0), one_channel(7, 40.0)
    t0 = sim.static_tip(np.zeros(9))
    lin = sim.static_tip(a) + sim.static_tip(b) - t0
    assert np.linalg.norm(sim.static_tip(a + b) - lin) > 1e-3


def test_step_overshoots_rings_and_settles(sim):
    sim.reset(0)
    p = one_channel(0, 40.0)
    final = sim.static_tip(p)[0]
    sim.command(p)
    x = []
    for _ in range(1000):
        sim.advance(0.005)
        x.append(sim.tip()[0])
    x = np.array(x)
    overshoot = (x.min() - final) / final
    assert overshoot == pytest.approx(0.34, abs=0.01)   # README: about 34 % (damping ratio 0.15)
    # ringing: the error changes sign several times
    err = x - final
    crossings = np.count_nonzero(np.diff(np.sign(err[20:])) != 0)
    assert crossings >= 4
    # settled after 5 s: within the hysteresis of the steady state
    assert abs(x[-1] - final) < 0.02 * abs(final)
    assert np.all(np.abs(x[-100:] - x[-1]) < 2e-4)
    # the modes at rest (README: 1.8, 8.2 and 23 Hz, each twice)
    np.testing.assert_allclose(sim.plant.mode_freqs_hz, np.repeat([1.842, 8.246, 23.17], 2), rtol=2e-3)


def test_pneumatic_dead_time_lag_and_saturation():
    s = Simulator(seed=0)
    cfg = s.config.pneumatics
    s.command(np.full(9, 60.0))                    # clamped to 40
    s.advance(cfg.dead_time_s - 0.001)
    assert np.all(s.plant.true_pressures_kpa() == 0.0)
    s.advance(0.001 + cfg.tau_fill_s)
    assert np.allclose(s.plant.true_pressures_kpa(), 40.0 * (1 - np.exp(-1)), rtol=1e-9)
    s.advance(2.0)
    p = s.plant.true_pressures_kpa()
    assert np.all(p <= 40.0) and np.all(p > 39.9)
    s.command(np.zeros(9))
    s.advance(cfg.dead_time_s + cfg.tau_vent_s)
    assert np.allclose(s.plant.true_pressures_kpa(), p * np.exp(-1), rtol=1e-6)
    meas = np.array([s.pressures_kpa() for _ in range(400)]) - s.plant.true_pressures_kpa()
    assert np.std(meas) == pytest.approx(cfg.sensor_noise_kpa, rel=0.1)


@pytest.mark.slow
def test_hysteresis_up_down_sweep_differs():
    s = Simulator(seed=0)
    up, down = [], []
    levels = np.linspace(0.0, 40.0, 41)
    for pk in levels:                                # quasi-static: 3 s per level, settled
        s.command(one_channel(0, pk))
        s.advance(3.0)
        up.append(s.tip()[0])
    for pk in levels[::-1]:
        s.command(one_channel(0, pk))
        s.advance(3.0)
        down.append(s.tip()[0])
    up, down = np.array(up), np.array(down)[::-1]
    gap = np.abs(up - down)
    span = abs(up[-1] - up[0])
    # README: a loop of 2.5 % of the range, 1.7 mm on a 67 mm sweep of channel 0
    assert span == pytest.approx(0.0674, abs=0.0005)
    assert gap.max() == pytest.approx(0.0017, abs=0.0001)
    assert gap[20] == pytest.approx(0.00154, abs=0.0001)
    # the sweep down stays more bent than the sweep up (the loop is traversed one way)
    assert np.all(down[5:-1] < up[5:-1])


def test_more_payload_more_sag():
    sags = [make(mount_tilt_deg=45.0, payload_kg=m).static_tip(np.zeros(9))[1] for m in (0.0, 0.1, 0.2)]
    np.testing.assert_allclose(sags, [0.0814, 0.1001, 0.1148], atol=0.001)   # README: 81, 100, 115 mm
    # hanging straight: a bent arm is pulled back towards the vertical and down
    p = np.zeros(9)
    p[[0, 3, 6]] = 30.0
    tips = [make(payload_kg=m).static_tip(p) for m in (0.0, 0.1, 0.2)]
    np.testing.assert_allclose([np.hypot(*t[:2]) for t in tips], [0.0938, 0.0846, 0.0770], atol=0.0005)
    assert tips[2][2] > tips[0][2]


def test_static_map_is_smooth(sim):
    rng = np.random.default_rng(3)
    P = rng.uniform(0, 40, (6, 9))
    d = rng.normal(size=(6, 9))
    d *= 0.01 / np.linalg.norm(d, axis=1, keepdims=True)
    diff = np.linalg.norm(sim.static_tip(P + d) - sim.static_tip(P), axis=1)
    assert np.all(diff < 0.01 * 5e-3)              # < 5 mm/kPa


def test_static_tips_inside_documented_workspace(sim):
    rng = np.random.default_rng(1)
    P = np.concatenate([rng.uniform(0, 40, (40, 9)), rng.choice([0.0, 40.0], (40, 9))])
    T = sim.static_tip(P)
    assert np.all(workspace.inside_static(T))
    # and the extreme the README documents is reached: opposite the first bellows of every segment
    corner = sim.static_tip(np.tile([40.0, 0, 0], 3))
    assert corner[0] == pytest.approx(-workspace.STATIC_LATERAL_MAX_M, abs=2e-3)


def test_dynamic_tip_inside_documented_envelope():
    s = Simulator(seed=2)
    rng = np.random.default_rng(2)
    T = []
    for k in range(300):
        if k % 4 == 0:
            s.command(rng.choice([0.0, 40.0], 9))
        s.advance(0.05)
        T.append(s.tip())
    T = np.array(T)
    assert np.all(workspace.inside_dynamic(T))
    assert np.all(np.linalg.norm(T, axis=1) <= L_TOTAL + 1e-12)


@pytest.mark.slow
def test_tracker_noise_latency_and_dropouts():
    s = Simulator(seed=4)
    s.command(np.tile([10.0, 30.0, 0.0], 3))
    s.advance(3.0)                                  # settle, then measure against the truth
    errs, n_frames0, drops0 = [], s.stats['frames'], s.stats['dropouts']
    truth = {}
    for _ in range(2000):
        truth[round(s.t / 0.05)] = s.tip()          # the frame stamped now measures this
        for g in s.advance(0.05):
            assert g.available - g.stamp == pytest.approx(0.05)
            k = round(g.stamp / 0.05)
            if k in truth:
                errs.append(g.position - truth[k])
    errs = np.array(errs)
    assert np.std(errs, axis=0) == pytest.approx([2.5e-4] * 3, rel=0.1)
    assert np.all(np.abs(errs.mean(axis=0)) < 3e-5)
    frac = (s.stats['dropouts'] - drops0) / (s.stats['frames'] - n_frames0)
    assert 0.003 < frac < 0.04                      # 1 % of frames start a dropout of 1.5 frames



def test_tracker_bias_offsets_every_sample_and_not_the_arm():
    """tracker.bias_m: each reported sample is the same run's sample plus the bias (the same noise,
    the same dropouts), and the arm itself does not move."""
    bias = [0.003, -0.002, 0.001]
    runs = []
    for b in ([0.0, 0.0, 0.0], bias):
        s = Simulator(SimConfig().with_overrides({'tracker.bias_m': b}), seed=5)
        s.command(np.tile([10.0, 30.0, 0.0], 3))
        samples, tips = [], []
        for _ in range(60):
            samples += s.advance(0.05)
            tips.append(s.tip())
        runs.append((np.array([g.stamp for g in samples]), np.array([g.position for g in samples]),
                     np.array(tips)))
    (t0, p0, tip0), (t1, p1, tip1) = runs
    assert len(t0) >= 50 and np.array_equal(t0, t1)
    np.testing.assert_allclose(p1 - p0, np.tile(bias, (len(p0), 1)), rtol=0, atol=1e-12)
    assert np.array_equal(tip0, tip1)


@pytest.mark.slow
def test_integration_error_against_a_fine_step():
    """README, Numerics: 10 s of 40 kPa bang-bang steps, the default 25 ms step against 0.5 ms:
    0.05 mm RMS, 0.12 mm max."""
    err = step_error_m()
    assert np.sqrt(np.mean(err ** 2)) == pytest.approx(0.049e-3, abs=0.005e-3)
    assert err.max() == pytest.approx(0.123e-3, abs=0.01e-3)


def test_fast_gravity_matches_the_potential_gradient():
    s = make(mount_tilt_deg=37.0, payload_kg=0.15, tip_offset_m=0.02)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.normal(0, 0.3, 6)
        ref = s.kinematics.gravity_force_reference(q)
        assert np.abs(s.kinematics.gravity_force_single(q) - ref).max() < 1e-8
        assert np.abs(ref).max() > 0.05
