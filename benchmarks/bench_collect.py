#!/usr/bin/env python3
"""Speed of data collection: collect_sim to N tuples, then load_bags on the bag it wrote.

Target (issue 4): the paper's 45,607 tuples in at most a couple of minutes on these machines.
Prints wall and CPU seconds of collect_sim, tuples per second, the bag size, and the time the
dataset loader takes to read it back (and checks it finds exactly N tuples).
"""
import argparse
import sys
import tempfile
import time
from pathlib import Path

from dkmpc_model.data.collect_sim import collect
from dkmpc_model.data.loading import load_bags


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--tuples', type=int, default=45607, help='tuples to collect (default 45607, the paper)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--storage', default='mcap', choices=['mcap', 'sqlite3'])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'bag'
        c0 = time.process_time()
        res = collect(bag, args.tuples, seed=args.seed, storage=args.storage, progress=False)
        cpu = time.process_time() - c0
        size = sum(f.stat().st_size for f in bag.iterdir())
        t0 = time.perf_counter()
        trajs = load_bags(bag)
        load_s = time.perf_counter() - t0
    print(f"collect_sim --tuples {args.tuples} ({args.storage}): {res['wall_s']:.1f} s wall, {cpu:.1f} s CPU, "
          f"{args.tuples / res['wall_s']:.0f} tuples/s, {res['sim_s']:.0f} s simulated "
          f"({res['sim_s'] / res['wall_s']:.0f}x real time), {res['dropouts']} dropped frames, "
          f"bag {size / 1e6:.1f} MB")
    print(f'load_bags: {trajs.n_tuples} tuples in {len(trajs.segments)} segments in {load_s:.1f} s')
    ok = trajs.n_tuples == args.tuples
    print('tuples match' if ok else f'MISMATCH: asked {args.tuples}, loaded {trajs.n_tuples}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
