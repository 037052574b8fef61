"""The deep Koopman network and its losses: shapes, gradients, hand-computed terms, export."""
import numpy as np
import pytest
import torch

from dkmpc_model.models.koopman_model import load_model
from dkmpc_model.models.losses import (
    LossWeights,
    koopman_losses,
    l2_penalty,
    linear_loss,
    mean_sq_norm,
    pred_loss,
    recon_loss,
)
from dkmpc_model.models.network import DeepKoopman, NetConfig
from dkmpc_model.models.scaling import MinMaxScaler


def test_paper_architecture_and_shapes():
    net = DeepKoopman()
    enc = [m for m in net.encoder if isinstance(m, torch.nn.Linear)]
    dec = [m for m in net.decoder if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in enc] == [(3, 128), (128, 256), (256, 12)]
    assert [(m.in_features, m.out_features) for m in dec] == [(12, 128), (128, 256), (256, 3)]
    assert sum(isinstance(m, torch.nn.ReLU) for m in net.encoder) == 2     # none after the output
    assert not isinstance(net.encoder[-1], torch.nn.ReLU)
    assert net.A.weight.shape == (12, 12) and net.A.bias is None
    assert net.B.weight.shape == (12, 9) and net.B.bias is None
    x = torch.zeros(5, 7, 3)
    assert net.encode(x).shape == (5, 7, 12)
    assert net.decode(net.encode(x)).shape == (5, 7, 3)
    assert net.rollout(torch.zeros(5, 12), torch.zeros(5, 4, 9)).shape == (5, 4, 12)
    small = DeepKoopman(NetConfig(n_x=2, n_u=4, n_z=6, encoder_widths=(8,), decoder_widths=(5, 7)))
    assert small.encode(torch.zeros(1, 2)).shape == (1, 6)
    assert small.decode(torch.zeros(1, 6)).shape == (1, 2)


def test_every_parameter_gets_a_gradient():
    torch.manual_seed(0)
    net = DeepKoopman()
    Xw, Uw = torch.randn(8, 6, 3) * 0.5, torch.rand(8, 5, 9) * 2 - 1
    out = koopman_losses(net, Xw, Uw, LossWeights(l2=1e-3))
    out['total'].backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_loss_primitives_on_hand_computed_values():
    a = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
    b = torch.tensor([[0.0, 0.0], [3.0, 4.0]])
    # per-sample squared norms 5 and 25 -> mean 15
    for f in (mean_sq_norm, recon_loss, linear_loss, pred_loss):
        assert float(f(a, b)) == pytest.approx(15.0)
    assert float(l2_penalty([torch.tensor([[1.0, -2.0]]), torch.tensor([3.0])])) == pytest.approx(14.0)


def identity_net(a, B):
    """n_x = n_z = 2 with phi = phi^-1 = identity (relu(x) - relu(-x)), A = a I, B given."""
    net = DeepKoopman(NetConfig(n_x=2, n_u=1, n_z=2, encoder_widths=(4,), decoder_widths=(4,)))
    W1 = torch.tensor([[1.0, 0], [0, 1], [-1, 0], [0, -1]])
    W2 = torch.tensor([[1.0, 0, -1, 0], [0, 1, 0, -1]])
    with torch.no_grad():
        for seq in (net.encoder, net.decoder):
            seq[0].weight.copy_(W1)
            seq[0].bias.zero_()
            seq[2].weight.copy_(W2)
            seq[2].bias.zero_()
        net.A.weight.copy_(a * torch.eye(2))
        net.B.weight.copy_(torch.tensor(B))
    return net


def test_each_loss_term_on_a_hand_computed_case():
    # One window, m = 2: x0 = (1, 0), x1 = (1, 1), x2 = (0, 2); u = 1, 1; A = 0.5 I, B = (1, 0)^T.
    net = identity_net(0.5, [[1.0], [0.0]])
    Xw = torch.tensor([[[1.0, 0.0], [1.0, 1.0], [0.0, 2.0]]])
    Uw = torch.tensor([[[1.0], [1.0]]])
    with torch.no_grad():
        out = koopman_losses(net, Xw, Uw, LossWeights(recon=1, pred=2, linear=3, l2=0.5, decoded=4))
        paper = koopman_losses(net, Xw, Uw, LossWeights(decoded=0.0, l2=0.0))
    assert float(out['recon']) == pytest.approx(0.0, abs=1e-12)          # identity auto-encoder
    # one-step: A x0 + B u0 = (1.5, 0) vs x1 (1, 1) -> 0.25 + 1 = 1.25
    #           A x1 + B u1 = (1.5, 0.5) vs x2 (0, 2) -> 2.25 + 2.25 = 4.5  -> mean 2.875
    assert float(out['linear']) == pytest.approx(2.875)
    # rollout: z1 = (1.5, 0), z2 = (1.75, 0); pred: |x2 - z2|^2 = 1.75^2 + 4 = 7.0625
    assert float(out['pred']) == pytest.approx(7.0625)
    # decoded: mean(|x1 - z1|^2, |x2 - z2|^2) = mean(1.25, 7.0625) = 4.15625
    assert float(out['decoded']) == pytest.approx(4.15625)
    # l2: W1 and W2 of both MLPs: 4 ones each -> 16
    assert float(out['l2']) == pytest.approx(16.0)
    assert float(out['total']) == pytest.approx(2 * 7.0625 + 3 * 2.875 + 0.5 * 16 + 4 * 4.15625)
    # per-feature weights (2, 0) of the decoded term: mean(2 * 0.5^2, 2 * 1.75^2) = 3.3125
    with torch.no_grad():
        weighted = koopman_losses(net, Xw, Uw, LossWeights(), torch.tensor([2.0, 0.0]))
    assert float(weighted['decoded']) == pytest.approx(3.3125)
    assert float(paper['decoded']) == 0.0
    assert float(paper['total']) == pytest.approx(7.0625 + 2.875)


@pytest.mark.parametrize('dtype, tol', [(torch.float64, 1e-12), (torch.float32, 1e-5)])
def test_numpy_artifact_matches_torch(tmp_path, dtype, tol):
    torch.manual_seed(3)
    net = DeepKoopman().to(dtype)
    with torch.no_grad():                               # a non-trivial A and B
        net.A.weight.mul_(0.9).add_(0.05 * torch.randn(12, 12, dtype=dtype))
    lo, hi = np.array([-0.1, -0.1, 0.3]), np.array([0.1, 0.1, 0.45])
    ulo, uhi = np.zeros(9), np.full(9, 40.0)
    model = load_model(net.to_model(MinMaxScaler(lo, hi), MinMaxScaler(ulo, uhi))
                       .save(tmp_path / 'm.npz'))
    rng = np.random.default_rng(0)
    x = rng.uniform(lo, hi, size=(64, 3))
    U = rng.uniform(0, 40, size=(64, 10, 9))
    xn = torch.tensor(model.normalize_x(x), dtype=dtype)
    un = torch.tensor(model.normalize_u(U), dtype=dtype)
    with torch.no_grad():
        z_t = net.encode(xn).double().numpy()
        Z_t = net.rollout(net.encode(xn), un)
        xr_t = net.decode(Z_t).double().numpy()
    assert np.max(np.abs(model.encode(x) - z_t)) < tol
    assert np.max(np.abs(model.normalize_x(model.rollout(x, U)) - xr_t)) < tol
    assert np.max(np.abs(model.encode_normalized(xn.double().numpy()) - z_t)) < tol


def test_physical_decoded_weights_follow_the_axis_ranges():
    from dkmpc_model.training.deep import decoded_weights
    scaling = MinMaxScaler(np.zeros(3), np.array([0.2, 0.2, 0.02]))
    assert decoded_weights('normalised', scaling) is None
    w = decoded_weights('physical', scaling).numpy()
    assert w[0] == pytest.approx(w[1]) and w[0] / w[2] == pytest.approx(100.0)
    assert w.mean() == pytest.approx(1.0)
    with pytest.raises(ValueError, match='decoded_metric'):
        decoded_weights('mm', scaling)


def test_reconstructing_the_tips_weighs_only_the_first_features_of_recon_and_decoded():
    """--reconstruct tips: recon and decoded see the state's first k features (the tips) alone; the
    latent terms and the encoder's input stay the whole state."""
    torch.manual_seed(0)
    net = DeepKoopman(NetConfig(n_x=8, n_u=2, n_z=6))
    Xw, Uw = torch.randn(16, 4, 8), torch.randn(16, 3, 2)
    full = koopman_losses(net, Xw, Uw)
    tips = koopman_losses(net, Xw, Uw, reconstructed=3)
    with torch.no_grad():
        Z = net.encode(Xw)
        x0 = net.decode(Z[:, 0])
        Zh = net.rollout(Z[:, 0], Uw)
        dec = net.decode(Zh)
    assert tips['recon'].item() == pytest.approx(((Xw[:, 0, :3] - x0[:, :3]) ** 2).sum(-1).mean().item(), rel=1e-6)
    assert tips['decoded'].item() == pytest.approx(((Xw[:, 1:, :3] - dec[..., :3]) ** 2).sum(-1).mean().item(), rel=1e-6)
    assert tips['recon'] < full['recon'] and tips['decoded'] < full['decoded']
    for term in ('linear', 'pred', 'l2'):
        assert tips[term].item() == full[term].item()


def test_reconstructed_features_follow_the_option_and_the_tips_width():
    from dkmpc_model.training.deep import decoded_weights, reconstructed_features
    assert reconstructed_features('state', 15, 87) is None
    assert reconstructed_features('tips', 15, 87) == 15
    assert reconstructed_features('tips', 3, 3) is None          # the paper's state: the tip is the state
    with pytest.raises(ValueError, match='reconstruct'):
        reconstructed_features('inputs', 15, 87)
    scaling = MinMaxScaler(np.zeros(4), np.array([0.2, 0.2, 0.02, 40.0]))
    assert decoded_weights('physical', scaling, 3).shape == (3,)
