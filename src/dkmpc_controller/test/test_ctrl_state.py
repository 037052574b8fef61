"""The controller with a model whose state has measured pressures and past inputs: the pressure
state is required (missing or stale: hold, then vent, as without a pose), the latency is counted
from the stamps, and the state's inputs are those applied before the measurement."""
import numpy as np

from dkmpc_controller.control_loop import ControlLoop
from dkmpc_controller.mpc import KoopmanMPC, MPCConfig
from dkmpc_controller.reference_track import ReferenceTrack
from dkmpc_controller.testing.fake_model import pressure_model

TIP = np.array([0.0, 0.0, 0.445])


def loop_for(model, **kw):
    mpc = KoopmanMPC(model, MPCConfig(horizon=5, delay_source='stamps', q_scaling='none'))
    loop = ControlLoop(mpc, 0.05, pose_timeout_s=0.5, hold_timeout_s=1.0, delay_source='stamps', **kw)
    loop.on_reference(ReferenceTrack(np.array([0.0, 100.0]), np.vstack([TIP, TIP])))
    return mpc, loop


def test_no_pressure_state_holds_then_vents_and_a_fresh_one_resumes():
    m = pressure_model()
    assert m.needs_pressure and m.n_x == 21
    mpc, loop = loop_for(m)
    t = 0.0
    words = []
    for _ in range(40):                          # poses, never a pressure state
        loop.on_pose(t - 0.05, TIP, t)
        u, rep = loop.tick(t)
        words.append(rep.status.word)
        t += 0.05
    assert words[0] == 'hold' and 'no pressure state yet' in str(loop.tick(t)[1].status)
    assert words[-1] == 'vent'
    for _ in range(5):                           # pressure states arrive: planning resumes
        loop.on_pressure(t - 0.05, np.full(9, 5.0), t)
        loop.on_pose(t - 0.05, TIP, t)
        u, rep = loop.tick(t)
        t += 0.05
    assert rep.status.word == 'solved', rep.status
    assert np.all((u >= 0) & (u <= 40))
    for _ in range(12):                          # pressures stop, poses go on: stale after 0.5 s
        loop.on_pose(t - 0.05, TIP, t)
        u, rep = loop.tick(t)
        t += 0.05
    assert rep.status.word == 'hold' and 'no pressure state for' in str(rep.status)


def test_latency_counted_from_stamps_and_inputs_before_the_measurement():
    m = pressure_model(1)
    mpc, loop = loop_for(m)
    seen = []
    real = mpc.step

    def spy(*a, **kw):
        seen.append(kw.get('delay'))
        return real(*a, **kw)
    mpc.step = spy
    t = 0.0
    for _ in range(6):
        loop.on_pressure(t, np.full(9, 5.0), t)
        loop.on_pose(t - 0.05, TIP, t)           # one tracker period of latency
        loop.tick(t)
        t += 0.05
    assert seen[-1] == 1                          # the command sent at the pose's stamp
    hist = list(mpc.buffer.inputs)
    past = mpc.buffer.inputs_before(1, 1)
    np.testing.assert_allclose(past[0], hist[-2])      # u_(k-1): the one before the newest


def test_a_dropped_frame_is_not_a_new_history_sample_and_is_predicted_over():
    from dkmpc_controller.testing.fake_model import FakeKoopmanModel
    m = FakeKoopmanModel(n_x=6, n_z=10, x_lo=(-0.1, -0.1, 0.3) * 2, x_hi=(0.1, 0.1, 0.45) * 2)
    m.history, m.n_tip = 1, 3
    seen = []
    enc = m.encode
    m.encode = lambda X: (seen.append(np.array(X)), enc(X))[1]
    mpc = KoopmanMPC(m, MPCConfig(horizon=3, offset_free='none'))
    calls = []
    step = mpc.step
    mpc.step = lambda *a, **kw: (calls.append(kw), step(*a, **kw))[1]
    loop = ControlLoop(mpc, 0.05, pose_timeout_s=0.5)
    loop.on_reference(ReferenceTrack(np.array([0.0, 100.0]), np.vstack([[0, 0, 0.4]] * 2)))
    a, b = np.array([0.01, 0, 0.40]), np.array([0.02, 0, 0.41])
    loop.on_pose(0.00, a, 0.00)
    loop.tick(0.01)
    loop.on_pose(0.05, b, 0.05)
    loop.tick(0.06)
    loop.tick(0.11)                       # the frame of 0.10 was dropped: b again
    loop.on_pose(0.15, a, 0.15)
    loop.tick(0.16)
    np.testing.assert_allclose(seen[1], np.r_[b, a])
    np.testing.assert_allclose(seen[2], np.r_[b, a])          # not [b, b]
    np.testing.assert_allclose(seen[3], np.r_[a, b])
    assert [(c['delay'], c['fresh']) for c in calls] == [(0, True), (0, True), (1, False), (0, True)]


def _closed_loop_record(delay_source, seconds=12.0, seed=4):
    """The in-process closed loop (closed_loop_in_process's order of events) with a model of the default state
    (tip + 2 earlier tips + 2 previous inputs): every state the MPC encoded for a fresh pose, with the
    pose's stamp; every tip sample and every command sent, with their stamps, as a recorder has them."""
    from chordata_sim.simulator import Simulator
    from dkmpc_controller.testing.fake_model import FakeKoopmanModel
    lo = [-0.1, -0.1, 0.3] * 3 + [0.0] * 18
    hi = [0.1, 0.1, 0.48] * 3 + [40.0] * 18
    m = FakeKoopmanModel(n_x=27, n_z=30, x_lo=lo, x_hi=hi, seed=2, rho=0.5)
    m.history, m.input_history, m.n_tip = 2, 2, 3
    encoded = []
    enc = m.encode
    m.encode = lambda X: (encoded.append(np.array(X)), enc(X))[1]
    mpc = KoopmanMPC(m, MPCConfig(horizon=4, offset_free='none', delay_source=delay_source, r=[1.0]))
    sim = Simulator(seed=seed)
    dt = sim.tracker_period
    loop = ControlLoop(mpc, dt, delay_source=delay_source)
    loop.on_reference(ReferenceTrack(np.array([0.0, 100.0]), np.vstack([[0.01, 0.0, 0.445]] * 2)))
    states, samples, commands = {}, [], []
    for _ in range(int(seconds / dt)):
        now = sim.t
        n_before = len(encoded)
        u, rep = loop.tick(now)
        if rep.status.planning and loop._stale == 0 and len(encoded) > n_before:
            states[loop.pose[0]] = encoded[n_before]
        sim.command(u)
        commands.append((now, np.asarray(u, float)))
        for s in sim.advance(dt):
            loop.on_pose(s.stamp, s.position, s.available)
            samples.append((s.stamp, np.asarray(s.position, float)))
    return mpc.spec, states, samples, commands


def _trained_states(spec, samples, commands):
    """What training builds from the same recording: the alignment rule, then stack_state."""
    from dkmpc_model.data.loading import align_samples
    from dkmpc_model.models.state import stack_state
    ns = lambda t: np.array([int(round(v * 1e9)) for v in t], dtype=np.int64)
    segs, _ = align_samples(ns([s[0] for s in samples]), np.array([s[1] for s in samples]),
                            ns([c[0] for c in commands]), np.array([c[1] for c in commands]))
    rows = {}
    for seg in segs:
        st = stack_state(seg, spec)
        if st is not None:
            rows.update({round(t, 9): x for t, x in zip(st.t, st.x)})
    return rows


def test_the_controller_feeds_the_model_the_state_training_built_to_the_bit():
    """Train/serve parity through the online path: the closed loop on the simulator (ControlLoop's
    latency counting from stamps, the tracker's dropouts and latency), recorded as a bag would record
    it; every state the MPC encoded for a fresh pose equals the row training builds for that sample
    from the recording (align_samples + stack_state), bit for bit.  With delay_source fixed (0) the
    inputs in the state are one command too new: the skew this test exists to catch."""
    spec, states, samples, commands = _closed_loop_record('stamps')
    rows = _trained_states(spec, samples, commands)
    common = [t for t in states if round(t, 9) in rows]
    assert len(common) > 150, (len(states), len(rows))
    for t in common:
        np.testing.assert_array_equal(states[t], rows[round(t, 9)], err_msg=f'sample at {t:.3f} s')
    spec, states, samples, commands = _closed_loop_record('fixed')
    rows = _trained_states(spec, samples, commands)
    common = [t for t in states if round(t, 9) in rows]
    assert sum(not np.array_equal(states[t], rows[round(t, 9)]) for t in common) > 0.9 * len(common)
