"""The controller with a model whose state has measured pressures and past inputs: the pressure
state is required (missing or stale: hold, then vent, as without a pose), the latency is counted
from the stamps, and the state's inputs are those applied before the measurement."""
import numpy as np

from dkmpc_controller.control_loop import ControlLoop
from dkmpc_controller.fake_model import pressure_model
from dkmpc_controller.mpc import KoopmanMPC, MPCConfig
from dkmpc_controller.reference_track import ReferenceTrack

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
    for k in range(40):                          # poses, never a pressure state
        loop.on_pose(t - 0.05, TIP, t)
        u, rep = loop.tick(t)
        words.append(rep.status.word)
        t += 0.05
    assert words[0] == 'hold' and 'no pressure state yet' in str(loop.tick(t)[1].status)
    assert words[-1] == 'vent'
    for k in range(5):                           # pressure states arrive: planning resumes
        loop.on_pressure(t - 0.05, np.full(9, 5.0), t)
        loop.on_pose(t - 0.05, TIP, t)
        u, rep = loop.tick(t)
        t += 0.05
    assert rep.status.word == 'solved', rep.status
    assert np.all((u >= 0) & (u <= 40))
    for k in range(12):                          # pressures stop, poses go on: stale after 0.5 s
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
    for k in range(6):
        loop.on_pressure(t, np.full(9, 5.0), t)
        loop.on_pose(t - 0.05, TIP, t)           # one tracker period of latency
        loop.tick(t)
        t += 0.05
    assert seen[-1] == 1                          # the command sent at the pose's stamp
    hist = list(mpc.buffer.inputs)
    past = mpc.buffer.inputs_before(1, 1)
    np.testing.assert_allclose(past[0], hist[-2])      # u_(k-1): the one before the newest


def test_a_dropped_frame_is_not_a_new_history_sample_and_is_predicted_over():
    from dkmpc_controller.fake_model import FakeKoopmanModel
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
