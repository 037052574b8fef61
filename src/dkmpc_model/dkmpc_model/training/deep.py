"""Training the deep Koopman model: Adam, mini-batches of m-step windows, early stopping.

``train_deep(train, val, scalers, config)`` takes Trajectories (dkmpc_model.data.dataset) or any
objects with ``windows(m)``, normalises with the (x, u) scalers it is given (fitted on the
training split: ``train.fit_scalers()``; the model file keeps them),
trains seeded with Adam, evaluates the validation loss after every epoch and returns the network
with the best validation weights.  Two schedules:

- ``cosine`` (the default): a fixed budget of ``updates`` batch updates (as many whole epochs as
  that takes, or ``epochs`` where given), the rate annealed along a half cosine from ``lr`` to
  ``lr * lr_final``.  Measured on the demo's data (dkmpc_model README, "The deep model"): batch 64 at
  lr 5e-3 over 9000 updates (20 epochs) reached a validation loss of 0.0152, the plateau rule at
  lr 1e-3 0.0202 in the 26 epochs a 270 s limit allowed; a budget in updates fits a data set of any
  size (a small one runs more epochs);
- ``plateau`` (``--paper-hyperparameters``, with the paper's Table II: lr 1e-3, batch 64): the
  rate halves after ``lr_decay_patience`` epochs without progress, and training stops after
  ``patience`` epochs without improvement or at ``epochs``.

No wall clock decides the model: ``time_limit_s`` (0: none, the default) is a guard a user asks
for, and the report then says that the model depends on the machine's speed; past
``warn_after_s`` the log says so once and training goes on.
"""
import contextlib
import copy
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from dkmpc_model.models.losses import LossWeights, koopman_losses
from dkmpc_model.models.network import DeepKoopman, NetConfig

TERMS = ('total', 'recon', 'linear', 'pred', 'decoded', 'l2')
SCHEDULES = ('cosine', 'plateau')


@dataclass
class TrainConfig:
    schedule: str = 'cosine'
    updates: int = 9000             # cosine: batch updates in all (20 epochs of the paper-size data)
    lr_final: float = 0.01          # cosine: the last rate, a fraction of lr
    epochs: int | None = None       # cosine: the budget in epochs instead of `updates`; plateau: the
                                    # epoch limit (None: 60)
    batch_size: int = 64
    lr: float = 5e-3
    m: int = 10
    patience: int = 6               # plateau: stop after this many epochs without improvement
    min_rel_improvement: float = 1e-3
    lr_decay_patience: int = 3      # plateau: halve the rate after this many epochs without progress
    seed: int = 0
    threads: int = 1
    time_limit_s: float = 0.0       # 0: none; else stop before an epoch that would end past it
    warn_after_s: float = 300.0     # say once that training runs past the 5-minute budget
    decoded_metric: str = 'normalised'   # 'normalised' | 'physical' (weights by squared ranges)
    reconstruct: str = 'state'      # 'state' | 'tips': what recon and decoded weigh (losses.py)
    weights: LossWeights = field(default_factory=LossWeights)
    net: NetConfig = field(default_factory=NetConfig)

    def to_dict(self):
        d = asdict(self)
        d['net'] = self.net.to_dict()
        return d

    @classmethod
    def paper(cls, **kw):
        """The paper's Table II (Adam, lr 1e-3, batch 64) with the plateau rule."""
        return cls(**{'schedule': 'plateau', 'lr': 1e-3, 'batch_size': 64, **kw})


@dataclass
class TrainResult:
    net: DeepKoopman
    history: list                 # one dict per epoch: epoch, time_s, lr, train_*, val_*
    best_epoch: int
    stopped: str                  # why training ended
    seconds: float


def _windows(trajs, m):
    Xw, Uw = trajs.windows(m)
    if len(Xw) == 0:
        raise ValueError(f'no window of {m + 1} samples in the data: record longer segments or lower m')
    return Xw, Uw


def normalise_windows(scalers, Xw, Uw):
    """Windows in physical units -> float32 tensors in normalised units; scalers: (x, u)."""
    x_scaler, u_scaler = scalers
    return (torch.from_numpy(x_scaler.transform(Xw).astype(np.float32)),
            torch.from_numpy(u_scaler.transform(Uw).astype(np.float32)))


RECONSTRUCT = ('state', 'tips')


def reconstructed_features(reconstruct, tip_width, n_x):
    """How many of the state's first features recon and decoded weigh: None (all) for 'state', the
    tips' (tip_width: the state's tips, newest first, come first) for 'tips'."""
    if reconstruct not in RECONSTRUCT:
        raise ValueError(f"reconstruct must be one of {', '.join(RECONSTRUCT)}, got {reconstruct!r}")
    if reconstruct == 'tips' and not tip_width:
        raise ValueError("reconstruct 'tips' needs the state's tip width (train_deep's tip_width)")
    if reconstruct == 'state' or tip_width >= n_x:
        return None
    return int(tip_width)


def decoded_weights(metric, x_scaler, k=None):
    """Per-feature weights of the decoded term over the first k features (None: all): None (normalised
    units) or, for 'physical', the squared half-ranges over their mean, so the term is the Euclidean
    tip error (rescaled)."""
    if metric == 'normalised':
        return None
    if metric != 'physical':
        raise ValueError(f"decoded_metric must be 'normalised' or 'physical', got {metric!r}")
    half2 = x_scaler.half_range[:k] ** 2
    return torch.tensor(half2 / half2.mean(), dtype=torch.float32)


@torch.no_grad()
def evaluate(net, Xw, Uw, weights, batch=4096, fw=None, reconstructed=None):
    """Mean of every loss term over windows (tensors), weighted by batch size."""
    net.eval()
    sums = dict.fromkeys(TERMS, 0.0)
    n = len(Xw)
    for s in range(0, n, batch):
        out = koopman_losses(net, Xw[s:s + batch], Uw[s:s + batch], weights, fw, reconstructed)
        k = len(Xw[s:s + batch])
        for t in TERMS:
            sums[t] += float(out[t]) * k
    return {t: v / n for t, v in sums.items()}


def _progress(iterable, enabled, **kw):
    """A bar per epoch on a terminal only: in a log file the epoch line below says it all."""
    from dkmpc_model.progress import iterate
    return iterate(iterable, enabled, **kw)


def flushing_denormals():
    """Whether this thread's CPU flushes denormal floats to zero now (torch.set_flush_denormal has no getter)."""
    return bool((torch.tensor([1e-320], dtype=torch.float64) * 1.0 == 0).item())


@contextlib.contextmanager
def denormals_flushed():
    """Denormal floats flushed to zero inside, the caller's setting restored after: the flag is the CPU's,
    for the whole thread, and left set it broke whatever ran next in the process (hypothesis refuses to
    draw floats when subnormals vanish: a test that ran after an in-process training failed)."""
    was = flushing_denormals()
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(was)


def train_deep(train, val, scalers, config=None, progress=True, log=print, device='cpu', tip_width=None):
    """Train on `train`, early-stop on `val`. scalers: (x, u) scaling.MinMaxScaler fitted on the
    training split (train.fit_scalers()). device: 'cpu' or 'cuda' (device.resolve_device); the returned
    network is on the CPU either way. tip_width: the state's tip features (its first), which
    ``reconstruct: tips`` weighs alone. Returns TrainResult."""
    # As the losses fall, gradients reach denormal floats, which x86 CPUs compute up to 4x
    # slower (measured: epochs went from 3 s to 12 s after epoch 7); flush them to zero.
    with denormals_flushed():
        return _train_deep(train, val, scalers, config, progress, log, device, tip_width)


def _train_deep(train, val, scalers, config, progress, log, device, tip_width):
    cfg = copy.deepcopy(config or TrainConfig())
    torch.manual_seed(cfg.seed)
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    Xtr, Utr = normalise_windows(scalers, *_windows(train, cfg.m))
    Xva, Uva = normalise_windows(scalers, *_windows(val, cfg.m))
    net_cfg = NetConfig(**dict(asdict(cfg.net), n_x=Xtr.shape[-1], n_u=Utr.shape[-1]))
    cfg.net = net_cfg
    net = DeepKoopman(net_cfg)      # initialised on the CPU: the same weights for a seed on any device
    rec = reconstructed_features(cfg.reconstruct, tip_width, net_cfg.n_x)
    fw = decoded_weights(cfg.decoded_metric, scalers[0], rec)
    if device != 'cpu':
        net = net.to(device)
        Xtr, Utr, Xva, Uva = (t.to(device) for t in (Xtr, Utr, Xva, Uva))
        fw = fw.to(device) if fw is not None else None
    if cfg.schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {', '.join(SCHEDULES)}, got {cfg.schedule!r}")
    # foreach: Adam's update as one call over all parameters, not a Python loop over them: the same
    # arithmetic per element (the same model, to the bit), and the default training 125.4 -> 119.9 s
    # on a quiet 2-core machine (docs/results.md, "What a model costs").
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, foreach=True)
    gen = torch.Generator().manual_seed(cfg.seed)
    n = len(Xtr)
    n_batches = math.ceil(n / cfg.batch_size)
    cosine = cfg.schedule == 'cosine'
    epochs = cfg.epochs or (math.ceil(cfg.updates / n_batches) if cosine else 60)
    total = epochs * n_batches if cosine else None

    def cosine_lr(update):          # the rate of update number `update` (0-based) of `total`
        return cfg.lr * (cfg.lr_final + (1.0 - cfg.lr_final) * 0.5 * (1.0 + math.cos(math.pi * update / total)))
    history, best, best_state, best_epoch = [], math.inf, None, 0
    since_best, since_progress, warned = 0, 0, False
    t0 = time.monotonic()
    stopped = (f'schedule complete: {total} updates, the rate annealed from {cfg.lr:g} to {cfg.lr * cfg.lr_final:g}'
               if cosine else f'reached {epochs} epochs')
    log(f'training the deep Koopman model on {device}: {n} training windows, {len(Xva)} validation windows '
        f'of m = {cfg.m} steps, batch {cfg.batch_size}, {n_batches} batches per epoch, '
        + (f'{epochs} epochs ({total} updates, cosine from lr {cfg.lr:g})' if cosine else
           f'lr {cfg.lr:g} halved on plateaus, up to {epochs} epochs'))
    for epoch in range(1, epochs + 1):
        net.train()
        perm = torch.randperm(n, generator=gen).to(device)     # drawn on the CPU: same batches anywhere
        running = dict.fromkeys(TERMS, 0.0)
        bar = _progress(range(n_batches), progress, desc=f'epoch {epoch:3d}', leave=False, mininterval=0.5, unit='batch')
        for i in bar:
            if cosine:
                for g in opt.param_groups:
                    g['lr'] = cosine_lr((epoch - 1) * n_batches + i)
            idx = perm[i * cfg.batch_size:(i + 1) * cfg.batch_size]
            out = koopman_losses(net, Xtr[idx], Utr[idx], cfg.weights, fw, rec)
            opt.zero_grad(set_to_none=True)
            out['total'].backward()
            opt.step()
            for t in TERMS:
                running[t] += float(out[t].detach())
            if hasattr(bar, 'set_postfix') and (i % 25 == 0 or i == n_batches - 1):   # a drawn bar
                k = i + 1
                bar.set_postfix(loss=f"{running['total'] / k:.2e}", rec=f"{running['recon'] / k:.1e}",
                                pred=f"{running['pred'] / k:.1e}", dec=f"{running['decoded'] / k:.1e}",
                                refresh=False)
        train_terms = {t: v / n_batches for t, v in running.items()}
        val_terms = evaluate(net, Xva, Uva, cfg.weights, fw=fw, reconstructed=rec)
        score = val_terms['total'] - cfg.weights.l2 * val_terms['l2']   # the data terms
        elapsed = time.monotonic() - t0
        history.append({'epoch': epoch, 'time_s': elapsed, 'lr': opt.param_groups[0]['lr'],
                        'val_score': score,
                        **{f'train_{t}': v for t, v in train_terms.items()},
                        **{f'val_{t}': v for t, v in val_terms.items()}})
        improved = score < best * (1.0 - cfg.min_rel_improvement)
        if score < best:
            best, best_state, best_epoch = score, copy.deepcopy(net.state_dict()), epoch
        since_best = 0 if improved else since_best + 1
        since_progress = 0 if improved else since_progress + 1
        log(f'epoch {epoch:3d}  {elapsed:6.1f} s  train {train_terms["total"]:.3e}  '
            f'val {score:.3e} (recon {val_terms["recon"]:.2e}, linear {val_terms["linear"]:.2e}, '
            f'pred {val_terms["pred"]:.2e}, decoded {val_terms["decoded"]:.2e})'
            f'{"  *" if best_epoch == epoch else ""}')
        if not cosine and since_best >= cfg.patience:
            stopped = f'early stop: no validation improvement for {cfg.patience} epochs'
            break
        if not cosine and cfg.lr_decay_patience and since_progress >= cfg.lr_decay_patience:
            for g in opt.param_groups:
                g['lr'] *= 0.5
            since_progress = 0
        if cfg.warn_after_s and elapsed > cfg.warn_after_s and not warned:
            warned = True
            log(f'train: note: {elapsed:.0f} s, past the {cfg.warn_after_s:.0f} s budget; training goes on '
                '(the stopping rule does not depend on time)')
        epoch_s = elapsed - (history[-2]['time_s'] if len(history) > 1 else 0.0)
        if cfg.time_limit_s and epoch < epochs and elapsed + epoch_s > cfg.time_limit_s:
            stopped = (f'time limit {cfg.time_limit_s:g} s: the next epoch would pass it (this model '
                       'depends on the machine\'s speed)')
            break
    net.load_state_dict(best_state)
    net = net.cpu()
    net.eval()
    return TrainResult(net, history, best_epoch, stopped, time.monotonic() - t0)


def plot_history(history, path, title='deep Koopman training'):
    """The training curve (train and validation loss per epoch, log scale) as a PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    ep = [h['epoch'] for h in history]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    axes[0].semilogy(ep, [h['train_total'] for h in history], label='train total')
    axes[0].semilogy(ep, [h['val_score'] for h in history], label='validation (data terms)')
    axes[0].set_xlabel('epoch')
    axes[0].set_ylabel('loss')
    axes[0].legend()
    axes[0].set_title(title)
    for t in ('recon', 'linear', 'pred', 'decoded'):
        vals = [h[f'val_{t}'] for h in history]
        if any(v > 0 for v in vals):
            axes[1].semilogy(ep, vals, label=f'val {t}')
    axes[1].set_xlabel('epoch')
    axes[1].set_title('validation terms')
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
