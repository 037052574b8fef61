"""What the mpc node does each tick, without ROS: freshness, plausibility, hold then vent, the MPC step.

    loop = ControlLoop(mpc, dt=0.05, pose_timeout_s=0.5, on_pose_timeout='hold', hold_timeout_s=2.0)
    loop.on_pose(stamp_s, xyz, now_s)         # NaN and implausible poses are counted and ignored
    loop.on_reference(track)                   # a ReferenceTrack (absolute times) or None
    loop.on_channels(n)                        # the channel count the valves report
    loop.stage(mpc.retune(cfg), reference_lead_s=0.1, names=['q'])   # a run-time change, for the next tick
    u_kpa, report = loop.tick(now_s)           # the command (None: send nothing) and a StepReport

Rules:
- A pose is used only if finite and plausible (KoopmanMPC.implausible: within the training range
  plus a margin, and within a physical bound): an implausible pose counts as no pose.
- No pose yet, or none for longer than pose_timeout_s: no new plan.  The command is the last one
  sent (hold) for at most hold_timeout_s, then 0 kPa on every channel (vent); on_pose_timeout='vent'
  vents at once.  Planning resumes when a pose arrives.  Losing the tracker thus never leaves the
  arm pressurised with nobody watching it (a held command would keep feeding the valve watchdog).
- No reference: hold (the arm keeps its last command while it is watched).
- The valves report another channel count than the model's n_u: nothing is sent (status
  'refused'), the valve watchdog vents.
- The references of the horizon are sampled at now + reference_lead_s + k dt, k = 1..H.
- Latency: every command sent is remembered with its time; with delay_source 'stamps' the MPC
  predicts the measured state over the commands sent at or after the pose's stamp (the tracker's
  latency, measured each step); 'fixed': over delay_steps of them.
- Both pairings (latency, pressures) are the training's alignment rule: dkmpc_model.data.alignment.
- A run-time change (stage) is put in use at the start of the next tick, never inside one: what it
  needs was built before (KoopmanMPC.retune), the swap only assigns; that tick's status notes
  'retuned: NAMES'.
- A model whose state has measured pressures (loop.on_pressure): the pose is paired with the last
  pressure state stamped at or before it, at most pressure_max_age_s older.  No
  pressure state yet, none for longer than pose_timeout_s, or none that pairs with the pose: as no
  pose (hold, then vent).
"""
import threading
from collections import deque
from dataclasses import replace

import numpy as np

from dkmpc_model.data import alignment

from .status import Status, StepReport

ON_TIMEOUT = ('hold', 'vent')


def pressure_max_age_for(model, dt):
    """The oldest pressure state that pairs with a pose (alignment.py: the training rule), from the
    model's tip period (the control period where the model does not say)."""
    return alignment.pressure_max_age_s((getattr(model, 'metadata', None) or {}).get('dt') or dt)


class ControlLoop:
    def __init__(self, mpc, dt, pose_timeout_s=0.5, on_pose_timeout='hold', reference_lead_s=0.0,
                 hold_timeout_s=2.0, delay_source='fixed', delay_steps=0, pressure_max_age_s=None):
        if on_pose_timeout not in ON_TIMEOUT:
            raise ValueError(f'on_pose_timeout={on_pose_timeout!r}: choose one of {ON_TIMEOUT}')
        if dt <= 0 or pose_timeout_s <= 0 or hold_timeout_s < 0:
            raise ValueError(f'dt ({dt}) and pose_timeout_s ({pose_timeout_s}) must be > 0, '
                             f'hold_timeout_s ({hold_timeout_s}) >= 0')
        if delay_source not in ('stamps', 'fixed') or delay_steps < 0:
            raise ValueError(f"delay_source={delay_source!r} (stamps | fixed), delay_steps={delay_steps} (>= 0)")
        self.mpc, self.dt = mpc, float(dt)
        self.delay_source, self.delay_steps = delay_source, int(delay_steps)
        self.pose_timeout_s, self.on_pose_timeout = float(pose_timeout_s), on_pose_timeout
        self.hold_timeout_s = float(hold_timeout_s)
        self.reference_lead_s = float(reference_lead_s)
        self.track = None
        self.pose = None               # (stamp_s, xyz, received_s)
        self.nan_poses = 0
        self.implausible_poses = 0
        self.last_implausible = None   # why the newest pose was refused (None: it was used)
        self.channel_mismatch = None
        self.last_cmd = mpc.initial_command_kpa()
        self.planning = False          # whether the last tick ran the MPC
        self._planned_stamp, self._stale = None, 0   # the pose last planned on; ticks on it since
        self.unreachable_steps = 0
        self.first_tick_s = None
        self._no_pressure_since = None
        self.sent = deque(maxlen=64)   # times of the commands sent, oldest first
        self.pressures = deque(maxlen=64)   # (stamp_s, pressures_kpa, received_s), oldest first
        self.pressure_max_age_s = (pressure_max_age_for(None, self.dt) if pressure_max_age_s is None
                                   else float(pressure_max_age_s))
        self._pending = None           # (tuning, reference_lead_s, names) staged for the next tick
        self._pending_lock = threading.Lock()    # stage() may run on another thread than tick()
        self._retuned = None           # the names swapped in at the start of this tick

    def stage(self, tuning=None, reference_lead_s=None, names=()):
        """A run-time change for the next tick: ``tuning`` (KoopmanMPC.retune; None: the MPC as it is),
        ``reference_lead_s`` (None: as it is); names: what changed (the status notes them).  A second
        change staged before that tick adds to the first."""
        with self._pending_lock:
            if self._pending is not None:
                t0, lead0, names0 = self._pending
                tuning = tuning if tuning is not None else t0
                reference_lead_s = reference_lead_s if reference_lead_s is not None else lead0
                names = list(names0) + [n for n in names if n not in names0]
            self._pending = (tuning, reference_lead_s, list(names))

    def _swap_pending(self):
        with self._pending_lock:
            pending, self._pending = self._pending, None
        self._retuned = None
        if pending is None:
            return
        tuning, lead, names = pending
        if tuning is not None:
            self.mpc.swap(tuning)
        if lead is not None:
            self.reference_lead_s = float(lead)
        self._retuned = names

    @property
    def needs_pressure(self):
        return self.mpc.needs_pressure

    def on_pressure(self, stamp_s, pressures_kpa, now_s):
        """A measured pressure state (kPa); non-finite ones are ignored."""
        p = np.asarray(pressures_kpa, dtype=float)
        if not np.isfinite(stamp_s) or not np.all(np.isfinite(p)):
            return False
        self.pressures.append((float(stamp_s), p, float(now_s)))
        return True

    def on_pose(self, stamp_s, xyz, now_s):
        xyz = np.asarray(xyz, dtype=float)
        if xyz.shape != (self.mpc.n_tip,) or not np.all(np.isfinite(xyz)) or not np.isfinite(stamp_s):
            self.nan_poses += 1
            return False
        why = self.mpc.implausible(xyz)
        if why is not None:
            self.implausible_poses += 1
            self.last_implausible = why
            return False
        self.last_implausible = None
        self.pose = (float(stamp_s), xyz, float(now_s))
        return True

    def on_reference(self, track):
        self.track = track

    def on_channels(self, n_channels, source='the valves'):
        """The channel count the valve driver (or sim) reports; a mismatch stops all commands."""
        n_u = self.mpc.n_u
        self.channel_mismatch = None if n_channels == n_u else (
            f'the model has {n_u} inputs but {source} report {n_channels} channels: wrong model or '
            'command topic at training?')

    def pose_age(self, now_s):
        return None if self.pose is None else now_s - self.pose[2]

    def _idle(self, why, vent, pose_fresh, ref_fresh):
        u = np.zeros(self.mpc.n_u) if vent else self.last_cmd.copy()
        self.mpc.notify_applied(u)   # the plan no longer matches what the arm receives; the input history
        self.planning = False
        self.last_cmd = u
        return u, StepReport(Status('vent' if vent else 'hold', why), pose_fresh=pose_fresh,
                             reference_fresh=ref_fresh)

    def _with_counts(self, report):
        if self._retuned:
            report.status = report.status.with_note('retuned: ' + ', '.join(self._retuned))
        for name, n in (('nan_poses', self.nan_poses), ('implausible_poses', self.implausible_poses)):
            if n:
                report.status = report.status.with_note(f'{name}={n}')
        return report

    def _lost(self, now_s, age, ref_fresh, why=None, lost_since=None):
        """The command while there is no usable pose: hold, then vent after hold_timeout_s."""
        if why is not None:
            pass
        elif self.last_implausible is not None:
            why = f'pose implausible: {self.last_implausible}'
        else:
            why = 'no pose yet' if age is None else f'no pose for {age:.2f} s'
        if lost_since is None:
            lost_since = self.first_tick_s if self.pose is None else self.pose[2] + self.pose_timeout_s
        held = now_s - lost_since
        vent = (self.on_pose_timeout == 'vent' and age is not None) or held > self.hold_timeout_s
        if vent and self.on_pose_timeout == 'hold':
            why += f' (held {self.hold_timeout_s:g} s, hold_timeout_s)'
        return self._idle(why, vent, False, ref_fresh)

    def _sent(self, now_s, u):
        if u is not None:
            self.sent.append(float(now_s))

    def tick(self, now_s):
        self._swap_pending()           # at the tick boundary: the whole tick runs on one tuning
        if self.first_tick_s is None:
            self.first_tick_s = float(now_s)
        ref_fresh = self.track is not None
        if self.channel_mismatch is not None:
            self.planning = False
            return None, self._with_counts(StepReport(Status('refused', self.channel_mismatch),
                                                      reference_fresh=ref_fresh))
        age = self.pose_age(now_s)
        if age is None or age > self.pose_timeout_s:
            u, report = self._lost(now_s, age, ref_fresh)
            self._sent(now_s, u)
            return u, self._with_counts(report)
        if not ref_fresh:
            u, report = self._idle('no reference', False, True, False)
            self._sent(now_s, u)
            return u, self._with_counts(report)
        stamp, x, _ = self.pose
        pressure = None
        if self.needs_pressure:
            last = self.pressures[-1] if self.pressures else None
            p_age = None if last is None else now_s - last[2]
            pressure = None if p_age is None or p_age > self.pose_timeout_s else alignment.paired_pressure(
                self.pressures, stamp, self.pressure_max_age_s)
            if pressure is None:
                why = ('no pressure state yet' if last is None else f'no pressure state for {p_age:.2f} s'
                       if p_age > self.pose_timeout_s else
                       f'no pressure state within {self.pressure_max_age_s:.3f} s before the pose')
                if self._no_pressure_since is None:
                    self._no_pressure_since = (self.first_tick_s if last is None else
                                               min(now_s, last[2] + self.pose_timeout_s))
                u, report = self._lost(now_s, age, ref_fresh, why, self._no_pressure_since)
                self._sent(now_s, u)
                return u, self._with_counts(report)
            self._no_pressure_since = None
        H = self.mpc.horizon
        refs = self.track.horizon(now_s + self.reference_lead_s, self.dt, H)
        ref_now = self.track.sample([stamp])[0]
        # A pose planned on before (a dropped tracker frame): the state is as of that pose, and the
        # inputs sent since are predicted over, as for latency (and it is not a new history sample).
        self._stale = self._stale + 1 if stamp == self._planned_stamp else 0
        previous, self._planned_stamp = self._planned_stamp, stamp
        since = None
        if self.delay_source == 'stamps':
            delay = alignment.inputs_sent_since(self.sent, stamp)
            if self._stale == 0 and previous is not None:
                # the model steps between the two poses, by their stamps: a pose delivered late, after
                # ticks without one, follows the previous by fewer periods than ticks (a starved tracker
                # or simulator); the estimator predicts over that many (alignment.periods_between)
                since = alignment.periods_between(previous, stamp, self.dt)
        else:
            delay = self.delay_steps + self._stale
        u, info = self.mpc.step(x, refs, ref_now=ref_now, pressure=pressure, delay=delay, fresh=self._stale == 0,
                                since_previous=since)
        self._sent(now_s, u)
        self.planning = True
        self.last_cmd = u
        report = replace(info, pose_fresh=True, reference_fresh=True)
        if not info.reference_reachable:
            self.unreachable_steps += 1
            report.status = report.status.with_note('reference unreachable (outside the training data)')
        return u, self._with_counts(report)
