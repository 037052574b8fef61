"""A small in-memory object with the model artifact's API, for tests and examples.

It is NOT a trained model: a random stable (A, B) on a lifted state z = [x_n, tanh(W x_n + b)],
whose "decoder" is the first n_x entries, so the QP and the MPC logic can be checked without
the simulator or a trained artifact.
"""
import numpy as np

# The estimator the QP-mechanics tests run with: the reference integral on the fixed latency, the
# defaults before the observer.  A fake model has no training residuals, and the steady state of its
# random dynamics lies outside the bounds, so the default observer (offset_free: kalman) would warn
# and note an unreachable target in every status these tests compare (test_ctrl_estimator.py tests it).
MECHANICS = dict(offset_free='integral', delay_source='fixed')


class FakeKoopmanModel:
    kind = 'rbf'

    def __init__(self, n_x=3, n_u=9, n_z=8, seed=0, rho=0.9, x_lo=(-0.1, -0.1, 0.3),
                 x_hi=(0.1, 0.1, 0.45), u_lo=0.0, u_hi=40.0):
        rng = np.random.default_rng(seed)
        self.n_x, self.n_u, self.n_z = n_x, n_u, n_z
        self.model_id = f'fake-{seed}'
        A = rng.standard_normal((n_z, n_z))
        self.A = rho * A / max(abs(np.linalg.eigvals(A)))
        self.B = 0.3 * rng.standard_normal((n_z, n_u))
        self.W = rng.standard_normal((n_z - n_x, n_x))
        self.b = 0.1 * rng.standard_normal(n_z - n_x)
        self.x_lo, self.x_hi = np.asarray(x_lo, float)[:n_x], np.asarray(x_hi, float)[:n_x]
        self.u_lo, self.u_hi = float(u_lo), float(u_hi)
        self.metadata = {'fake': True}

    def normalize_x(self, x):
        return 2 * (np.asarray(x, float) - self.x_lo) / (self.x_hi - self.x_lo) - 1

    def denormalize_x(self, xn):
        return (np.asarray(xn, float) + 1) / 2 * (self.x_hi - self.x_lo) + self.x_lo

    def normalize_u(self, u):
        return 2 * (np.asarray(u, float) - self.u_lo) / (self.u_hi - self.u_lo) - 1

    def denormalize_u(self, un):
        return (np.asarray(un, float) + 1) / 2 * (self.u_hi - self.u_lo) + self.u_lo

    def encode(self, x):
        xn = self.normalize_x(x)
        return np.concatenate([xn, np.tanh(xn @ self.W.T + self.b)], axis=-1)

    def tip_readout(self):
        """The exact linear readout x_n = [I 0] z (the artifact's API: (W, b))."""
        n = getattr(self, 'n_tip', self.n_x)        # a state with history: the newest tip comes first
        return np.eye(n, self.n_z), np.zeros(n)

    def decode(self, z):
        return self.denormalize_x(np.asarray(z, float)[..., :self.n_x])

    def predict(self, x0, U_kpa):
        z = self.encode(x0)
        out = []
        for u in np.asarray(U_kpa, float):
            z = self.A @ z + self.B @ self.normalize_u(u)
            out.append(self.decode(z))
        return np.array(out)


def pressure_model(seed=0):
    """A real KoopmanModel (rbf, exact readout) whose state is the tip, 9 pressures and 1 past input."""
    from dkmpc_model.models.koopman_model import KoopmanModel
    rng = np.random.default_rng(seed)
    n_x, n_c = 3 + 9 + 9, 5
    n_z = n_x + n_c
    x_lo = np.r_[[-0.06, -0.06, 0.40], np.zeros(18)]
    x_hi = np.r_[[0.06, 0.06, 0.46], np.full(18, 40.0)]
    A = 0.9 * np.eye(n_z)
    B = rng.normal(scale=0.05, size=(n_z, 9))
    C = np.hstack([np.eye(n_x), np.zeros((n_x, n_c))])
    return KoopmanModel.rbf(rng.uniform(-1, 1, (n_c, n_x)), 0.5, A, B, C, (x_lo, x_hi),
                            (np.zeros(9), np.full(9, 40.0)),
                            meta={'history': 0, 'n_tip': 3, 'n_pressure': 9, 'input_history': 1, 'dt': 0.05})
