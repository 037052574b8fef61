"""The training loss of the deep Koopman model (paper Eq. 7-10, plus a decoded prediction term).

Every term is a squared Euclidean norm per sample (summed over the vector's components, as
the paper's ||.||_2^2), averaged over the samples of the batch. On a batch of windows
``Xw (b, m+1, n_x)``, ``Uw (b, m, n_u)`` (normalised units), with ``Z = phi(Xw)`` and
``z_hat_j`` the latent state rolled out j steps from ``phi(x_k)`` with A and B:

- ``recon``   (Eq. 7):  ||x_k - phi^-1(phi(x_k))||^2 on the first sample of each window (every
  sample is the first of a window once per epoch; decoding only x_k saves a third of the work);
- ``linear``  (Eq. 8):  ||phi(x_{j+1}) - (A phi(x_j) + B u_j)||^2 over the m pairs of a window;
- ``pred``    (Eq. 9):  ||phi(x_{k+m}) - z_hat_m||^2, the m-step latent prediction;
- ``decoded`` (not in the paper): ||x_{k+j} - phi^-1(z_hat_j)||^2 averaged over j = 1..m. The
  latent-only terms can be driven to zero by shrinking the latent scale without the model
  predicting well (koopman-notes.md); this term measures the prediction where it matters;
- with ``reconstructed`` (``train --reconstruct tips``), recon and decoded weigh the tips alone, not
  the past inputs a longer state holds: a latent of 32 cannot give back 8 past inputs of 9 channels,
  and the tips are all the MPC reads of it (its linear tip readout);
- ``l2``      (lambda4 ||W||^2): the sum of squares of the encoder and decoder weight matrices
  (not the biases, not A and B: shrinking A would bias the dynamics towards zero).

``total = recon_w * recon + pred_w * pred + linear_w * linear + l2_w * l2 + decoded_w * decoded``.
The defaults (LossWeights) were chosen by measurement; see the package README, "## Models".
"""
from dataclasses import asdict, dataclass

import torch


@dataclass
class LossWeights:
    recon: float = 1.0      # lambda1
    pred: float = 1.0       # lambda2
    linear: float = 1.0     # lambda3
    l2: float = 1e-7        # lambda4
    decoded: float = 1.0    # the decoded m-step prediction term; 0 gives the paper's loss

    def to_dict(self):
        return asdict(self)


def mean_sq_norm(a, b):
    """Mean over samples of ||a - b||^2 (the last axis is the vector)."""
    return ((a - b) ** 2).sum(dim=-1).mean()


def recon_loss(x, x_hat):
    return mean_sq_norm(x, x_hat)


def linear_loss(z_next, z_next_hat):
    return mean_sq_norm(z_next, z_next_hat)


def pred_loss(z_m, z_m_hat):
    return mean_sq_norm(z_m, z_m_hat)


def l2_penalty(weights):
    return sum((w ** 2).sum() for w in weights)


def koopman_losses(net, Xw, Uw, weights=None, decoded_feature_weights=None, reconstructed=None):
    """All terms and the weighted total, as a dict of scalar tensors.

    Xw: (b, m+1, n_x), Uw: (b, m, n_u), normalised. Terms with weight 0 are still computed
    (they are reported), except the decoded one, which is skipped to save the decoder passes.
    reconstructed: recon and decoded weigh only the state's first features (the tips; None: all of
    them); decoded_feature_weights, if given, has that many entries.
    """
    w = weights or LossWeights()
    k = reconstructed
    Z = net.encode(Xw)                                   # (b, m+1, n_z)
    out = {'recon': recon_loss(Xw[:, 0, :k], net.decode(Z[:, 0])[..., :k])}
    one_step = net.step(Z[:, :-1], Uw)                   # (b, m, n_z): A z_j + B u_j
    out['linear'] = linear_loss(Z[:, 1:], one_step)
    Z_hat = net.rollout(Z[:, 0], Uw)                     # (b, m, n_z)
    out['pred'] = pred_loss(Z[:, -1], Z_hat[:, -1])
    if w.decoded:
        err2 = (Xw[:, 1:, :k] - net.decode(Z_hat)[..., :k]) ** 2
        if decoded_feature_weights is not None:
            err2 = err2 * decoded_feature_weights
        out['decoded'] = err2.sum(dim=-1).mean()
    else:
        out['decoded'] = torch.zeros((), dtype=Xw.dtype, device=Xw.device)
    out['l2'] = l2_penalty(net.weight_matrices())
    out['total'] = (w.recon * out['recon'] + w.pred * out['pred'] + w.linear * out['linear']
                    + w.l2 * out['l2'] + w.decoded * out['decoded'])
    return out
