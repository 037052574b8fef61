#!/usr/bin/env python3
"""Speed of the chordata_sim core: real-time factor while producing tracker samples.

Steps the Simulator in-process the way data collection does (a new random pressure command
every few frames, advance one tracker period at a time) and prints the real-time factor
(simulated seconds per wall-clock second, one core) and the cost per tracker sample.
Also prints the integration error of the default substep against a 0.5 ms reference.
`--plant rod`: the Cosserat-rod plant (no accuracy check; its first start compiles its kernels).
"""
import argparse
import time

import numpy as np

from chordata_sim.numerics import step_error_m
from chordata_sim.simulator import Simulator


def run(sim_seconds, hold_frames, seed, plant='pcc'):
    sim = Simulator(seed=seed, plant=plant)
    sim.advance(sim.tracker_period)            # the rod: load (or compile) its kernels first
    sim.reset(seed)
    rng = np.random.default_rng(seed)
    n_frames = int(round(sim_seconds / sim.tracker_period))
    n_samples = 0
    t0 = time.perf_counter()
    c0 = time.process_time()
    for k in range(n_frames):
        if k % hold_frames == 0:
            sim.command(rng.uniform(0.0, 40.0, 9))
        n_samples += len(sim.advance(sim.tracker_period))
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return sim, n_samples, wall, cpu


def accuracy(seconds=10.0):
    err = step_error_m(seconds=seconds) * 1e3
    return float(np.sqrt(np.mean(err ** 2))), float(err.max())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=300.0, help='simulated seconds (default 300)')
    ap.add_argument('--hold-frames', type=int, default=4,
                    help='tracker frames between random commands (default 4 = 0.2 s)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--no-accuracy', action='store_true', help='skip the integration-error check')
    ap.add_argument('--plant', default='pcc', choices=('pcc', 'rod'))
    args = ap.parse_args()
    sim, n, wall, cpu = run(args.seconds, args.hold_frames, args.seed, args.plant)
    step = sim.config.integrator.substep_s if args.plant == 'pcc' else sim.config.rod.time_step_s
    print(f'plant {args.plant}, simulated {args.seconds:.0f} s: {n} tracker samples ({sim.stats["dropouts"]} '
          f'dropped frames), {sim.stats["substeps"]} steps of {step * 1e3:g} ms')
    print(f'wall {wall:.3f} s, cpu {cpu:.3f} s')
    print(f'real-time factor: {args.seconds / wall:.0f}x (wall), {args.seconds / cpu:.0f}x (cpu)')
    print(f'per tracker sample: {wall / max(n, 1) * 1e6:.0f} us; '
          f'45,607 samples at 20 Hz would take {45607 * wall / max(n, 1):.1f} s')
    if not args.no_accuracy and args.plant == 'pcc':
        rms, mx = accuracy()
        print(f'integration error of the default substep vs 0.5 ms (10 s of 40 kPa steps): '
              f'RMS {rms:.3f} mm, max {mx:.3f} mm')


if __name__ == '__main__':
    main()
