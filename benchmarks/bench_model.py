"""Benchmark of the models: `./dkmpc bench model [--tuples 45607] [--seed 0] [--paper-loss]`.

Collects a fresh simulator dataset of the paper's size with `collect_sim` (in-process, the
same topics and stamps as a live run), trains the deep Koopman model and the RBF Koopman
(EDMDc) baseline with the `train` defaults, and prints side by side: training time, and the
1-step and 10-step open-loop tip prediction errors (mm) on the held-out test split and on a
second, independently collected bag (another seed), with the persistence predictor.
"""
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dkmpc_model.data.loading import load_bags
from dkmpc_model.models.koopman_model import load_model
from dkmpc_model.train_cli import build_parser, run
from dkmpc_model.training.scoring import score


def collect(out, tuples, seed):
    t0 = time.monotonic()
    subprocess.run([sys.executable, '-m', 'dkmpc_model.collect_sim_cli', '--tuples', str(tuples),
                    '--out', str(out), '--seed', str(seed), '--no-progress'], check=True,
                   stdout=subprocess.DEVNULL)
    return time.monotonic() - t0


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--tuples', type=int, default=45607, help='training bag size (the paper: 45607)')
    p.add_argument('--holdout-tuples', type=int, default=6000, help='size of the second bag')
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--bag', help='use this training bag instead of collecting one')
    p.add_argument('--workdir', help='keep bags and models here (default: a temporary folder)')
    p.add_argument('--paper-loss', action='store_true', help='also train the deep model with the '
                   "paper's loss only (no decoded prediction term)")
    p.add_argument('--history', type=int, default=0, metavar='D',
                   help='train both models on the state with history D (default 0: the paper)')
    p.add_argument('--json', help='write the figures here')
    p.add_argument('train_args', nargs='*', help='extra `train` options for the deep model, after --')
    a = p.parse_args()
    work = Path(a.workdir or tempfile.mkdtemp(prefix='bench_model_'))
    work.mkdir(parents=True, exist_ok=True)
    bag = Path(a.bag) if a.bag else work / f'train_{a.tuples}_s{a.seed}'
    if not bag.exists():
        print(f'collecting {a.tuples} tuples (seed {a.seed}) into {bag} ...', flush=True)
        print(f'  {collect(bag, a.tuples, a.seed):.0f} s', flush=True)
    hold = work / f'holdout_{a.holdout_tuples}_s{a.seed + 1000}'
    if not hold.exists():
        collect(hold, a.holdout_tuples, a.seed + 1000)
    hold_trajs = load_bags([hold])

    runs = [('deep', 'deep', list(a.train_args)), ('rbf', 'rbf', [])]
    if a.paper_loss:
        runs.insert(1, ('deep, paper loss', 'deep', list(a.train_args) + ['--paper-loss']))
    rows = []
    for label, kind, extra in runs:
        out = work / f"model_{label.replace(', ', '_').replace(' ', '_')}.npz"
        if a.history:
            extra = [*extra, '--history', str(a.history)]
            label = f'{label} h{a.history}'
            out = out.with_name(out.stem + f'_h{a.history}.npz')
        args = build_parser().parse_args([str(bag), '--kind', kind, '--out', str(out),
                                          '--seed', str(a.seed), '--no-progress', *extra])
        print(f'\n=== {label}: train {" ".join(extra)}', flush=True)
        rep = run(args, log=lambda s: print(s, flush=True))
        h = score(load_model(out), hold_trajs, steps=10)
        rows.append({'model': label, 'model_id': rep['model_id'], 'train_s': rep['train_seconds'],
                     'test': rep['metrics'], 'holdout': h})

    t = rows[0]['test']
    print(f"\nbench_model: {t['samples']} test windows (held-out blocks of the {a.tuples}-tuple bag), "
          f"{rows[0]['holdout']['samples']} windows of an independent bag (seed {a.seed + 1000})")
    head = (f"{'model':18s}{'train s':>9s}{'1-step':>9s}{'10-step':>9s}{'10-mean':>9s}"
            f"{'| indep 1':>10s}{'10-step':>9s}   (RMSE mm)")
    print(head)
    print('-' * len(head))
    for r in rows:
        te, ho = r['test'], r['holdout']
        print(f"{r['model']:18s}{r['train_s']:9.1f}{te['one_step_rmse_mm']:9.2f}{te['n_step_rmse_mm']:9.2f}"
              f"{te['n_step_mean_mm']:9.2f}{ho['one_step_rmse_mm']:10.2f}{ho['n_step_rmse_mm']:9.2f}")
    ho = rows[0]['holdout']
    print(f"{'persistence':18s}{'':9s}{t['persistence_one_step_rmse_mm']:9.2f}"
          f"{t['persistence_n_step_rmse_mm']:9.2f}{t['persistence_n_step_mean_mm']:9.2f}"
          f"{ho['persistence_one_step_rmse_mm']:10.2f}{ho['persistence_n_step_rmse_mm']:9.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2))
    print(f'\nbags and models in {work}')


if __name__ == '__main__':
    main()
