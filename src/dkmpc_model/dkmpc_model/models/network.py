"""The deep Koopman network (paper Sec. II.C, Table II) as a torch module.

encoder phi:      MLP {n_x, 128, 256, n_z}, ReLU between layers, linear output
decoder phi^-1:   MLP {n_z, 128, 256, n_x}, ReLU between layers, linear output
A: n_z -> n_z, B: n_u -> n_z, both linear without bias (z+ = A z + B u)

The output layers have no activation: a ReLU there would clamp the latent state (and the
decoded tip, which lives in [-1, 1] after normalisation) to non-negative values, which a
linear latent model z+ = A z + B u cannot respect. A starts at the identity (a 20 Hz arm moves
little per step), B at small random values.
"""
from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from .koopman_model import KoopmanModel, model_entries
from .liftings import DeepLifting


@dataclass
class NetConfig:
    n_x: int = 3
    n_u: int = 9
    n_z: int = 12
    encoder_widths: tuple = field(default=(128, 256))
    decoder_widths: tuple = field(default=(128, 256))

    def to_dict(self):
        d = asdict(self)
        d['encoder_widths'] = list(self.encoder_widths)
        d['decoder_widths'] = list(self.decoder_widths)
        return d


def mlp(sizes):
    layers = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class DeepKoopman(nn.Module):
    """Encoder, decoder and the linear latent dynamics; all on normalised units."""

    def __init__(self, config=None):
        super().__init__()
        self.config = config or NetConfig()
        c = self.config
        self.encoder = mlp([c.n_x, *c.encoder_widths, c.n_z])
        self.decoder = mlp([c.n_z, *c.decoder_widths, c.n_x])
        self.A = nn.Linear(c.n_z, c.n_z, bias=False)
        self.B = nn.Linear(c.n_u, c.n_z, bias=False)
        with torch.no_grad():
            self.A.weight.copy_(torch.eye(c.n_z))
            self.B.weight.mul_(0.1)

    def encode(self, x):
        return self.encoder(x)

    def decode(self, z):
        return self.decoder(z)

    def step(self, z, u):
        """One latent step z+ = A z + B u."""
        return self.A(z) + self.B(u)

    def rollout(self, z0, U):
        """z0 (batch, n_z), U (batch, m, n_u) -> (batch, m, n_z): z_1..z_m."""
        zs = []
        z = z0
        for k in range(U.shape[1]):
            z = self.step(z, U[:, k])
            zs.append(z)
        return torch.stack(zs, dim=1)

    def weight_matrices(self):
        """The encoder and decoder weight matrices: what the L2 term (lambda4) penalises."""
        return [m.weight for m in (*self.encoder, *self.decoder) if isinstance(m, nn.Linear)]

    @staticmethod
    def _layers(seq):
        return [(m.weight.detach().cpu().double().numpy().copy(),
                 m.bias.detach().cpu().double().numpy().copy())
                for m in seq if isinstance(m, nn.Linear)]

    def file_entries(self, x_scaler, u_scaler, meta=None):
        """(arrays, meta) of the model file with these weights and the scalers (MinMaxScaler) of training."""
        return model_entries(self.A.weight.detach().cpu().double().numpy().copy(),
                             self.B.weight.detach().cpu().double().numpy().copy(),
                             x_scaler.range, u_scaler.range,
                             DeepLifting.file_entries(self._layers(self.encoder), self._layers(self.decoder)),
                             dict(meta or {}, net=self.config.to_dict()))

    def to_model(self, x_scaler, u_scaler, meta=None):
        """A numpy KoopmanModel with these weights and the scalers (MinMaxScaler) of training."""
        return KoopmanModel('deep', *self.file_entries(x_scaler, u_scaler, meta))
