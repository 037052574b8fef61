"""The model's state, the one definition that training, scoring and the controller use: the tip alone
(the paper), or with tip history, past inputs and pressures.

    x_k = [tip_k, tip_{k-1}, ..., tip_{k-D},  p_k,  u_{k-1}, ..., u_{k-K}]

D = ``history`` earlier tip samples (newest first), p_k the measured pressures paired with tip
sample k (``n_pressure`` values; alignment.py: the last pressure state stamped at or before t_k),
and K = ``input_history`` previous commands (u_{k-1} is the command of the interval before t_k,
the dataset's pairing; newest first). The paper's state is D = K = 0 and no pressures.

On the simulated arm the tip alone is not a state: its pneumatic lag and dead time and its
lightly damped bending modes make x_{k+1} depend on how the tip is moving and on the pressures
under way, which one tip sample cannot tell (see the README, "## Models"). `train --history D
--input-history K --pressure-topic T` trains on these states; the model file records
``history``, ``n_tip``, ``input_history``, ``n_pressure`` and ``pressure_topic``.  Training and
scoring build the states with ``stack_state``; the controller builds the same rows online with a
``StateBuffer`` (a parity test replays a bag through both, to the bit).
"""
from collections import deque
from dataclasses import dataclass

import numpy as np

from dkmpc_model.data.dataset import Segment


@dataclass(frozen=True)
class StateSpec:
    n_tip: int = 3
    history: int = 0
    n_pressure: int = 0
    input_history: int = 0
    n_u: int = 0

    @property
    def n_x(self):
        return self.n_tip * (self.history + 1) + self.n_pressure + self.input_history * self.n_u

    @property
    def raw_width(self):
        """Width of a loaded sample: the tip and, with pressures, the pressures."""
        return self.n_tip + self.n_pressure

    @property
    def start(self):
        """Samples a segment loses at its start: the past the first state needs."""
        return max(self.history, self.input_history)

    @property
    def plain(self):
        return self.history == 0 and self.input_history == 0

    @classmethod
    def of(cls, model):
        n_u = int(model.n_u)
        return cls(int(getattr(model, 'n_tip', model.n_x)), int(getattr(model, 'history', 0) or 0),
                   int(getattr(model, 'n_pressure', 0) or 0), int(getattr(model, 'input_history', 0) or 0), n_u)

    def assemble(self, tips, pressure=None, inputs=None, who='the model'):
        """The state (n_x,) from its parts: tips (history + 1, n_tip) m newest first, the pressures
        (n_pressure,) kPa, the previous inputs (input_history, n_u) kPa newest first (u_{k-1} first).
        Each part must have its size; a missing one is refused (ValueError naming `who`)."""
        parts = []
        for name, val, shape in (('tips', tips, (self.history + 1, self.n_tip)),
                                 ('pressure', pressure, (self.n_pressure,)),
                                 ('inputs', inputs, (self.input_history, self.n_u))):
            if shape[0] * shape[-1] == 0:
                continue
            if val is None:
                raise ValueError(f'{who} needs {name} of shape {shape} in its state')
            v = np.asarray(val, dtype=np.float64)
            if v.shape != shape:
                raise ValueError(f'{name} must be {shape} for {who}, got {v.shape}')
            parts.append(v.reshape(-1))
        return np.concatenate(parts) if len(parts) > 1 else parts[0].copy()

    @property
    def tip_width(self):
        """Values of a state that are tips: the tip now and the `history` earlier ones."""
        return self.n_tip * (self.history + 1)

    def layout(self):
        """The layout of a state row, in words (what /dkmpc/model_info and the encoder's refusals say)."""
        parts = [f'{self.history + 1} x {self.n_tip} tip values newest first']
        if self.n_pressure:
            parts.append(f'{self.n_pressure} pressures kPa')
        if self.input_history:
            parts.append(f'{self.input_history} x {self.n_u} previous inputs kPa newest first')
        return ', then '.join(parts)

    def rows(self, values, who='the model'):
        """Full states given flat, row-major -> (N, n_x); ValueError unless whole rows."""
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        if v.size % self.n_x:
            raise ValueError(f'states has {v.size} values, not whole rows of the state size n_x = {self.n_x} '
                             f'of {who} ({self.layout()})')
        return v.reshape(-1, self.n_x)

    def states_of_tips(self, tips, who='the model'):
        """Tips (N, n_tip) m in groups of history + 1, newest first -> states (N / (history + 1), n_x).
        ValueError when the state holds more than tips (pressures, inputs) or the groups are not whole."""
        t = np.asarray(tips, dtype=np.float64).reshape(-1, self.n_tip)
        if self.n_pressure or self.input_history:
            raise ValueError(f'{who} has a state of n_x = {self.n_x} ({self.layout()}): send it in states, '
                             'not points')
        if len(t) % (self.history + 1):
            raise ValueError(f'{who} has history {self.history}: send groups of {self.history + 1} points '
                             f'(newest first), got {len(t)}')
        return t.reshape(-1, self.n_x)

    def tips_of(self, states):
        """The tips of states (N, n_x) -> (N (history + 1), n_tip), each state's newest first."""
        return np.asarray(states)[:, :self.tip_width].reshape(-1, self.n_tip)


def stack_state(seg, spec):
    """A Segment of loaded samples ([tip, pressures]) -> the same stretch with model states,
    spec.start samples shorter at the start (None if too short)."""
    D, K, n_tip, n_p = spec.history, spec.input_history, spec.n_tip, spec.n_pressure
    if spec.plain:
        return seg
    s0 = spec.start
    T1 = len(seg.x)
    if T1 <= s0 + 1:
        return None
    n = T1 - s0
    tips = [seg.x[s0 - i:s0 - i + n, :n_tip] for i in range(D + 1)]
    parts = tips + ([seg.x[s0:, n_tip:n_tip + n_p]] if n_p else [])
    parts += [seg.u[s0 - j:s0 - j + n] for j in range(1, K + 1)]    # u_{k-j} for k = s0..T
    return Segment(np.concatenate(parts, axis=1), seg.u[s0:], seg.t[s0:], seg.bag)


class StateBuffer:
    """The state online, as ``stack_state`` builds it from a recording: push each tip sample and each
    input applied, read the state of the newest sample.

    Until enough samples have arrived the oldest tip and input kept stand in for the missing ones
    (training drops those first rows instead).  The inputs are kept in kPa, as sent (what the
    recording holds); ``delay`` counts the inputs sent after the newest tip sample (latency), which
    are not yet part of its state."""

    def __init__(self, spec, u_init_kpa, keep_inputs=0):
        self.spec = spec
        self.tips = deque(maxlen=spec.history + 1)          # newest first
        self.inputs = deque([np.array(u_init_kpa, dtype=float)],
                            maxlen=spec.input_history + 1 + int(keep_inputs))   # newest last

    def push_tip(self, tip, fresh=True):
        """A tip sample (n_tip,) m; fresh False: the sample pushed last, seen again (not a new sample)."""
        if fresh or not self.tips:
            self.tips.appendleft(np.array(tip, dtype=float))

    def push_input(self, u_kpa):
        self.inputs.append(np.array(u_kpa, dtype=float))

    def inputs_before(self, delay, n):
        """The n inputs applied before the newest sample, newest first (n, n_u) kPa: all but the `delay`
        newest, padded with the oldest kept."""
        h = list(self.inputs)
        before = h[:max(1, len(h) - delay)][::-1][:n]
        return before + [before[-1]] * (n - len(before))

    def inputs_after(self, delay):
        """The `delay` newest inputs (sent after the newest sample), oldest first."""
        return list(self.inputs)[len(self.inputs) - delay:] if delay > 0 else []

    def state(self, delay=0, pressure=None):
        """The model state (n_x,) of the newest tip sample: [tips newest first, pressures, u_{k-1}..u_{k-K}]."""
        spec = self.spec
        tips = list(self.tips)
        tips += [tips[-1]] * (spec.history + 1 - len(tips))
        inputs = self.inputs_before(delay, spec.input_history) if spec.input_history else None
        return spec.assemble(tips, pressure, inputs, 'the controller')


def stack_segment(seg, history):
    """A Segment of tips -> the same stretch with stacked tips, D samples shorter at the start."""
    return stack_state(seg, StateSpec(seg.x.shape[1], int(history)))


def state_names(trajs, spec):
    names = trajs.x_names or [f'x{j}' for j in range(trajs.n_x)]
    tip, p = names[:spec.n_tip], names[spec.n_tip:spec.n_tip + spec.n_pressure]
    u = trajs.u_names or [f'u{j}' for j in range(trajs.n_u)]
    out = [f'{n}[k-{i}]' if spec.history else n for i in range(spec.history + 1) for n in tip]
    return out + list(p) + [f'{n}[k-{j}]' for j in range(1, spec.input_history + 1) for n in u]


def with_state(trajs, history=0, input_history=0):
    """Loaded Trajectories (tips, and pressures if loaded) -> Trajectories of model states."""
    D, K = int(history), int(input_history)
    if D < 0 or K < 0:
        raise ValueError(f'history and input_history must be >= 0, got {history} and {input_history}')
    n_p = int(getattr(trajs, 'n_pressure', 0) or 0)
    spec = StateSpec(trajs.n_x - n_p, D, n_p, K, trajs.n_u)
    if spec.plain:
        return trajs
    segs = [s for s in (stack_state(seg, spec) for seg in trajs.segments) if s is not None]
    out = trajs.subset(segs)
    out.x_names = state_names(trajs, spec)
    out.n_x = spec.n_x
    return out


def with_history(trajs, history):
    """Trajectories (tips) -> Trajectories with stacked states; segments too short are dropped."""
    if int(history) < 0:
        raise ValueError(f'history must be >= 0, got {history}')
    return with_state(trajs, history, 0)
