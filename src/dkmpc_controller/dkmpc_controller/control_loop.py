"""What the mpc node does each tick, without ROS: freshness, hold/vent, NaN poses, the MPC step.

    loop = ControlLoop(mpc, dt=0.05, pose_timeout_s=0.5, on_pose_timeout='hold')
    loop.on_pose(stamp_s, xyz, now_s)         # NaN poses are counted and ignored
    loop.on_reference(track)                   # a ReferenceTrack (absolute times) or None
    u_kpa, report = loop.tick(now_s)           # the command to publish and a status dict

Rules: no pose yet, or none for longer than pose_timeout_s -> no new plan; the command is the
hold command (the last one sent) or vent (all zeros), and the status (a Status) says so; planning resumes
when a pose arrives.  No reference -> hold.  The references of the horizon are sampled at
now + reference_lead_s + k dt, k = 1..H.
"""
import numpy as np

from .status import Status

ON_TIMEOUT = ('hold', 'vent')


class ControlLoop:
    def __init__(self, mpc, dt, pose_timeout_s=0.5, on_pose_timeout='hold', reference_lead_s=0.0):
        if on_pose_timeout not in ON_TIMEOUT:
            raise ValueError(f'on_pose_timeout={on_pose_timeout!r}: choose one of {ON_TIMEOUT}')
        if dt <= 0 or pose_timeout_s <= 0:
            raise ValueError(f'dt ({dt}) and pose_timeout_s ({pose_timeout_s}) must be > 0')
        self.mpc, self.dt = mpc, float(dt)
        self.pose_timeout_s, self.on_pose_timeout = float(pose_timeout_s), on_pose_timeout
        self.reference_lead_s = float(reference_lead_s)
        self.track = None
        self.pose = None               # (stamp_s, xyz, received_s)
        self.nan_poses = 0
        self.last_cmd = mpc.initial_command_kpa()
        self.planning = False          # whether the last tick ran the MPC
        self.unreachable_steps = 0

    def on_pose(self, stamp_s, xyz, now_s):
        xyz = np.asarray(xyz, dtype=float)
        if xyz.shape != (self.mpc.n_tip,) or not np.all(np.isfinite(xyz)) or not np.isfinite(stamp_s):
            self.nan_poses += 1
            return False
        self.pose = (float(stamp_s), xyz, float(now_s))
        return True

    def on_reference(self, track):
        self.track = track

    def pose_age(self, now_s):
        return None if self.pose is None else now_s - self.pose[2]

    def _idle(self, why, vent, pose_fresh, ref_fresh):
        u = np.zeros(self.mpc.n_u) if vent else self.last_cmd.copy()
        if self.planning or vent:
            self.mpc.notify_applied(u)   # the plan no longer matches what the arm receives
        self.planning = False
        self.last_cmd = u
        return u, {'status': Status('vent' if vent else 'hold', why), 'pose_fresh': pose_fresh, 'reference_fresh': ref_fresh,
                   'tracking_error_m': float('nan')}

    def _with_counts(self, report):
        if self.nan_poses:
            report['status'] = report['status'].with_note(f'nan_poses={self.nan_poses}')
        return report

    def tick(self, now_s):
        age = self.pose_age(now_s)
        pose_fresh = age is not None and age <= self.pose_timeout_s
        ref_fresh = self.track is not None
        if not pose_fresh:
            why = 'no pose yet' if age is None else f'no pose for {age:.2f} s'
            u, rep = self._idle(why, self.on_pose_timeout == 'vent' and age is not None, False, ref_fresh)
            return u, self._with_counts(rep)
        if not ref_fresh:
            u, rep = self._idle('no reference', False, True, False)
            return u, self._with_counts(rep)
        stamp, x, _ = self.pose
        H = self.mpc.horizon
        refs = self.track.horizon(now_s + self.reference_lead_s, self.dt, H)
        ref_now = self.track.sample([stamp])[0]
        u, info = self.mpc.step(x, refs, ref_now=ref_now)
        self.planning = True
        self.last_cmd = u
        report = dict(info, pose_fresh=True, reference_fresh=True)
        if not info['reference_reachable']:
            self.unreachable_steps += 1
            report['status'] = report['status'].with_note('reference unreachable (outside the training data)')
        return u, self._with_counts(report)
