"""The controller's status: a word plus details, kept structured inside and rendered once (no rclpy).

    Status('hold', 'no pose for 0.62 s', notes=('nan_poses=3',)).text()
        -> 'hold: no pose for 0.62 s; nan_poses=3'

Words: solved (a plan from the QP), fallback (the shifted previous plan: the solver failed or was
late), hold (the last command repeated: no usable pose, at most hold_timeout_s, or no
reference), vent (0 kPa on every channel), refused (no command sent).  The text
is what ControllerStatus.qp_status carries (refused: nothing is sent at all, e.g. the
valves report another channel count than the model's); ``Status.parse`` reads it back for tools that only
have the message.
"""
import math
from dataclasses import dataclass, replace
from typing import Self

WORDS = ('solved', 'fallback', 'hold', 'vent', 'refused')


@dataclass(frozen=True)
class Status:
    word: str
    detail: str = ''
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.word not in WORDS:
            raise ValueError(f'status word {self.word!r}: one of {", ".join(WORDS)}')

    @property
    def planning(self) -> bool:
        """Whether the command came from the MPC (a plan or its fallback), not hold / vent."""
        return self.word in ('solved', 'fallback')

    def with_note(self, note: str) -> Self:
        return replace(self, notes=self.notes + (note,))

    def text(self) -> str:
        head = f'{self.word}: {self.detail}' if self.detail else self.word
        return '; '.join((head,) + tuple(self.notes))

    __str__ = text

    @classmethod
    def parse(cls, text: str) -> Self:
        head, *notes = text.split('; ')
        word, _, detail = head.partition(': ')
        return cls(word, detail, tuple(notes))


@dataclass
class StepReport:
    """What one control step did: KoopmanMPC.step fills the plan's part, ControlLoop the freshness; the
    mpc node maps it to ControllerStatus field by field."""
    status: Status
    tracking_error_m: float = math.nan    # |tip - reference at the pose's stamp|
    reference_reachable: bool = True      # every reference of the horizon inside the training range
    target_reachable: bool | None = None  # kalman: the steady-state target holds the last reference (None: no target)
    iterations: int = 0                   # QP iterations
    encode_time_s: float = 0.0            # the stages of the step (timing.py): the state and the encoder,
    estimate_time_s: float = 0.0          # the observer and the latency roll-out,
    target_time_s: float = 0.0            # the references and the steady-state target,
    qp_time_s: float = 0.0                # the QP's update, solve and cost,
    solve_time_s: float = 0.0             # the solver alone (inside qp)
    step_time_s: float = 0.0              # the whole step: state, estimate, target, QP, clip
    cost: float = math.nan                # the plan's cost (condense.py)
    fallback: bool = False                # the shifted previous plan was sent
    pose_fresh: bool = False              # ControlLoop: a usable pose within pose_timeout_s
    reference_fresh: bool = False         # ControlLoop: a reference to follow
