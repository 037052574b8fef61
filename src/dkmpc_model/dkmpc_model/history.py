"""An optional state with history: x_k^h = [x_k, x_{k-1}, ..., x_{k-D}] (newest first).

The paper's state is the tip alone (D = 0). On the simulated arm the tip alone is not a state:
its pneumatic lag and lightly damped bending modes make x_{k+1} depend on how the tip is moving,
and a past sample carries that (see the README, "## Models"). `train --history D` trains on
these stacked states; the model file records ``history`` and ``n_tip``, and a controller builds
the state with ``KoopmanModel.stack_history`` from its last D + 1 tip samples.
"""
import numpy as np

from .dataset import Segment


def stack_segment(seg, history):
    """A Segment of tips -> the same stretch with stacked states, D samples shorter at the start."""
    D = int(history)
    if D == 0:
        return seg
    T1 = len(seg.x)
    if T1 <= D + 1:
        return None
    x = np.concatenate([seg.x[D - i:T1 - i] for i in range(D + 1)], axis=1)
    return Segment(x, seg.u[D:], seg.t[D:], seg.bag)


def with_history(trajs, history):
    """Trajectories (tips) -> Trajectories with stacked states; segments too short are dropped."""
    D = int(history)
    if D < 0:
        raise ValueError(f'history must be >= 0, got {history}')
    if D == 0:
        return trajs
    segs = [s for s in (stack_segment(seg, D) for seg in trajs.segments) if s is not None]
    out = trajs.subset(segs)
    out.n_x = trajs.n_x * (D + 1)
    out.x_names = [f'{n}[k-{i}]' for i in range(D + 1) for n in (trajs.x_names or
                                                                   [f'x{j}' for j in range(trajs.n_x)])]
    return out
