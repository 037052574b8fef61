"""Closed-loop tracking on the simulator core, in-process, seeded: what `evaluate` runs.

    res = run_in_process(model, make_trajectory('O'), MPCConfig(), seed=0)
    res.metrics()   # {'mean_error_mm', 'rmse_mm', 'p95_error_mm', 'max_error_mm', 'step_p50_us', ...}

It reproduces what the mpc node does over DDS, step for step: every tracker period (the control
rate) the controller takes the newest tip sample delivered so far (the tracker's latency and
dropouts included), the references of the horizon by time (ControlLoop), and the command
takes effect at once in the simulator.  The reference path starts after `settle_s` s of holding
its first point (the arm starts at rest); the errors are measured over the path only, as the
paper does: the Euclidean distance between each measured tip sample and the reference at that
sample's stamp, averaged over the run.  The simulator is used as it is (no tuning of the plant).
"""
import numpy as np

from .closed_loop_result import ClosedLoopResult
from .control_loop import ControlLoop, pressure_max_age_for
from .mpc import KoopmanMPC, MPCConfig
from .reference_track import ReferenceTrack


def run_in_process(model, trajectory, config: MPCConfig | None = None, seed=0, sim_config=None,
                   settle_s=3.0, reference_lead_s=0.0, tail_s=0.0, pose_timeout_s=0.5, plant='pcc'):
    """Track (t, xyz) with KoopmanMPC(model, config) on a fresh Simulator(sim_config, seed, plant)."""
    from chordata_sim.simulator import Simulator

    t_path, xyz = trajectory
    sim = Simulator(sim_config, seed=seed, plant=plant)
    dt = sim.tracker_period
    cfg = config or MPCConfig()
    mpc = KoopmanMPC(model, cfg)
    loop = ControlLoop(mpc, dt, pose_timeout_s=pose_timeout_s, reference_lead_s=reference_lead_s,
                       delay_source=cfg.delay_source, delay_steps=cfg.delay_steps,
                       pressure_max_age_s=pressure_max_age_for(model, dt))
    track = ReferenceTrack(np.asarray(t_path, float) + settle_s, xyz)
    loop.on_reference(track)
    t_end = track.end + tail_s
    n_ticks = int(np.ceil(t_end / dt)) + 1
    stamps: list[float] = []
    tips: list[np.ndarray] = []
    us, tus, steps, solves, iters = [], [], [], [], []
    statuses: dict[str, int] = {}                      # status word -> ticks
    stages: dict[str, list[float]] = {k: [] for k in ('encode', 'estimate', 'target', 'qp')}
    true_at: dict[int, np.ndarray] = {}                # tick -> the simulator's true tip
    for _ in range(n_ticks):
        now = sim.t
        loop.on_pressure(now, sim.pressures_kpa(), now)     # the sim's pressure state, once per period
        u, rep = loop.tick(now)
        statuses[rep.status.word] = statuses.get(rep.status.word, 0) + 1
        if rep.status.planning:          # the MPC stepped (not hold, vent or refused)
            steps.append(rep.step_time_s)
            solves.append(rep.solve_time_s)
            iters.append(rep.iterations)
            for stage, v in stages.items():
                v.append(getattr(rep, f'{stage}_time_s'))
        sim.command(u)
        us.append(np.asarray(u, float))
        tus.append(now)
        true_at[round(now / dt)] = sim.tip()
        for s in sim.advance(dt):
            loop.on_pose(s.stamp, s.position, s.available)
            stamps.append(s.stamp)
            tips.append(np.asarray(s.position, float))
    t_s, tip_xyz = np.array(stamps), np.array(tips)
    keep = (t_s >= track.start) & (t_s <= track.end)
    ref = track.sample(t_s[keep])
    true_tip = np.array([true_at.get(int(round(s / dt)), np.full(3, np.nan)) for s in t_s[keep]])
    return ClosedLoopResult(t=t_s[keep] - track.start, tip=tip_xyz[keep], ref=ref, true_tip=true_tip,
                            u=np.array(us), t_u=np.array(tus) - track.start, step_s=np.array(steps),
                            statuses=statuses, solve_s=np.array(solves), iterations=np.array(iters),
                            stages={k: np.array(v) for k, v in stages.items()},
                            preview_s=cfg.horizon * dt + reference_lead_s)
