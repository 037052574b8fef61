"""The liftings of the two model kinds, numpy only: z = phi(x_n) and x_n = phi^-1(z) on normalised states.

deep: z = MLP_enc(x_n), x_n = MLP_dec(z) (ReLU between layers, a linear output layer);
rbf:  z = [x_n; exp(-|x_n - c_i|^2 / (2 w^2))], x_n = C z: the one RBF formula, which training's lift
      (training/rbf.py) uses too, so a model is fitted on exactly the features it is served.
Each class is built from a model file's arrays and metadata (model_file.py) and says what those must hold.
"""
import numpy as np

from .model_file import ModelFileError


def _layers(arrays, prefix):
    layers = []
    i = 0
    while f'{prefix}_W{i}' in arrays:
        if f'{prefix}_b{i}' not in arrays:
            raise ModelFileError(f'mismatched dimensions: {prefix}_W{i} has no {prefix}_b{i}')
        layers.append((np.asarray(arrays[f'{prefix}_W{i}'], dtype=np.float64),
                       np.asarray(arrays[f'{prefix}_b{i}'], dtype=np.float64)))
        i += 1
    if not layers:
        raise ModelFileError(f'mismatched dimensions: no {prefix}_W0 layer in a deep model')
    return layers


def _check_chain(layers, prefix, n_in, n_out):
    width = n_in
    for i, (W, b) in enumerate(layers):
        if W.ndim != 2 or W.shape[1] != width or b.shape != (W.shape[0],):
            raise ModelFileError(
                f'mismatched dimensions: {prefix} layer {i} has W {W.shape} and b {b.shape}, '
                f'expected W (*, {width}) and b (W rows,)')
        width = W.shape[0]
    if width != n_out:
        raise ModelFileError(f'mismatched dimensions: {prefix} ends at width {width}, expected {n_out}')



def _mlp(h, layers):
    """The MLP's forward pass: (W^T, b) layers, ReLU between them, a linear output layer."""
    last = len(layers) - 1
    for i, (Wt, b) in enumerate(layers):
        h = h @ Wt
        h += b
        if i < last:
            np.maximum(h, 0.0, out=h)
    return h


class DeepLifting:
    """The deep model's lift: z = MLP_enc(x_n), x_n = MLP_dec(z) (ReLU between layers)."""

    def __init__(self, arrays, meta, n_x, n_z):
        enc, dec = _layers(arrays, 'enc'), _layers(arrays, 'dec')
        _check_chain(enc, 'encoder', n_x, n_z)
        _check_chain(dec, 'decoder', n_z, n_x)
        # Inference layout: h @ W.T as a contiguous (in, out) matrix.
        self._enc_t = [(np.ascontiguousarray(W.T), b) for W, b in enc]
        self._dec_t = [(np.ascontiguousarray(W.T), b) for W, b in dec]

    @staticmethod
    def file_entries(encoder, decoder):
        """(arrays, meta) a model file holds for these layers: lists of (W (out, in), b (out,))."""
        arrays = {}
        for prefix, layers in (('enc', encoder), ('dec', decoder)):
            for i, (W, b) in enumerate(layers):
                arrays[f'{prefix}_W{i}'], arrays[f'{prefix}_b{i}'] = W, b
        return arrays, {'activation': 'relu'}

    def encode(self, xn):
        return _mlp(xn, self._enc_t)

    def decode(self, z):
        return _mlp(z, self._dec_t)

    def state_encoder(self, scaler):
        """x (n_x,) float64, m -> z (n_z,): encode for one state on buffers made here, the same
        arithmetic as ``encode`` (bitwise); see KoopmanModel.state_encoder."""
        lo, scale, layers = scaler.lo, scaler._scale, self._enc_t
        xn = np.empty(lo.shape)
        hidden = [(Wt, b, np.empty(Wt.shape[1])) for Wt, b in layers[:-1]]
        W_last, b_last = layers[-1]

        def encode_one(x):
            h = np.subtract(x, lo, out=xn)      # the scaler's (x - lo) * scale - 1, in place
            h *= scale
            h -= 1.0
            for Wt, b, out in hidden:
                np.matmul(h, Wt, out=out)
                out += b
                np.maximum(out, 0.0, out=out)
                h = out
            z = h @ W_last           # a fresh array: the caller may keep it
            z += b_last
            return z
        return encode_one


class RbfLifting:
    """The RBF model's lift: z = [x_n; exp(-|x_n - c_i|^2 / (2 w^2))], x_n = C z."""

    def __init__(self, arrays, meta, n_x, n_z):
        if 'centers' not in arrays or 'C' not in arrays:
            raise ModelFileError('mismatched dimensions: an rbf model needs centers and C arrays')
        self.centers = arrays['centers']
        if self.centers.ndim != 2 or self.centers.shape[1] != n_x:
            raise ModelFileError(
                f'mismatched dimensions: centers is {self.centers.shape}, expected (n_c, {n_x})')
        if n_z != n_x + self.centers.shape[0]:
            raise ModelFileError(
                f'mismatched dimensions: n_z = {n_z} but n_x + centres = '
                f'{n_x} + {self.centers.shape[0]}')
        self.C = arrays['C']
        if self.C.shape != (n_x, n_z):
            raise ModelFileError(f'mismatched dimensions: C is {self.C.shape}, expected ({n_x}, {n_z})')
        width = meta.get('rbf_width')
        if not isinstance(width, (int, float)) or not width > 0:
            raise ModelFileError(f'an rbf model needs a positive rbf_width in its metadata, got {width!r}')
        self._gamma = 1.0 / (2.0 * float(width) ** 2)
        self._C_t = np.ascontiguousarray(self.C.T)
        self._c_t = np.ascontiguousarray(self.centers.T)
        self._c_sq = np.sum(self.centers ** 2, axis=1)

    @staticmethod
    def file_entries(centers, width, C):
        """(arrays, meta) a model file holds: centres (n_c, n_x) and sigma, normalised units."""
        return {'C': C, 'centers': centers}, {'rbf_kernel': 'gaussian', 'rbf_width': float(width)}

    def encode(self, xn):
        # |x - c|^2 = |x|^2 - 2 x.c + |c|^2: one matrix product for all centres.
        d2 = np.sum(xn * xn, axis=-1, keepdims=True) - 2.0 * (xn @ self._c_t) + self._c_sq
        np.maximum(d2, 0.0, out=d2)
        d2 *= -self._gamma
        return np.concatenate([xn, np.exp(d2, out=d2)], axis=-1)

    def decode(self, z):
        return z @ self._C_t


# One lifting class per model kind: built from the file's arrays and metadata, it encodes
# normalised states and decodes latents. A new kind is one class here, nothing else.
LIFTINGS = {'deep': DeepLifting, 'rbf': RbfLifting}
MODEL_KINDS = tuple(LIFTINGS)
