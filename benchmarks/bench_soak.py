#!/usr/bin/env python3
"""Soak: the whole graph for an hour of simulated time (`./dkmpc bench soak`; not in the test suite).

chordata_sim at real_time_factor 10 publishing /clock, the encoder, the mpc and a reference node
(use_sim_time), the reference repeating the letters O, T, H, U and the step targets back to back,
and the recorder on the tip, pressure command, pressure state and status.  Reports the commands
per second held, the mpc step p99 over the run and per 10-minute window (simulated time), each
process's memory (RSS) at start and end, the recorder's lost tips (the tracker's dropouts are off,
so every 50 ms of simulated time has one tip: a gap is a lost message), fallbacks and vents.

    ./dkmpc bench soak [--model M.npz] [--sim-hours 1] [--rtf 10] [--out DIR] [--json FILE]
                       [--mpc-fifo-priority N]   (the mpc under `chrt -f N`: SCHED_FIFO, needs root)
                       [--mpc-cpu N]             (the mpc alone on core N, every other process on the
                                                  other cores: `taskset -c`)
"""
import argparse
import csv
import glob
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dkmpc_common import topics

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tools' / 'testing'))
TOPICS = (topics.TIP, topics.PRESSURE_CMD, topics.PRESSURE_STATE, topics.STATUS)
TRACKER_PERIOD_S = 0.05


def reference_csv(path):
    """O, T, H, U and the targets (steps), one after the other, 2 s apart: one CSV lap."""
    from dkmpc_controller.trajectories import make_trajectory
    rows, t_off = [], 0.0
    for name in ('O', 'T', 'H', 'U', 'targets'):
        t, xyz = make_trajectory(name)
        rows += [(t_off + ti, *p) for ti, p in zip(t, xyz)]
        t_off += float(t[-1]) + 2.0
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(('t', 'x', 'y', 'z'))
        w.writerows(rows)
    return t_off


def rss_mb(pid):
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float('nan')


def cpu_s(pid):
    """CPU seconds (user + system) the process has used."""
    try:
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return float('nan')


def default_model():
    """The demo's DK-MPC model if it ran, else a small one (8,000 tuples, 20 epochs, about a minute;
    the test suite's small_models), trained once into runs/bench-soak/."""
    found = sorted(glob.glob(str(ROOT / 'runs' / 'cache' / '*' / 'dkmpc-*.npz')))
    if found:
        return found[0]
    import subprocess

    from dkmpc_ros.processes import executable_path
    d = ROOT / 'runs' / 'bench-soak'
    if not (d / 'deep.npz').is_file():
        d.mkdir(parents=True, exist_ok=True)
        print(f'soak: no runs/cache model; training a small one into {d}', flush=True)
        for exe, *a in (('collect_sim', '--tuples', 8000, '--out', d / 'bag', '--seed', 3, '--no-progress'),
                        ('train', d / 'bag', '--kind', 'deep', '--out', d / 'deep.npz', '--no-progress',
                         '--epochs', 20, '--threads', 1)):
            if exe == 'collect_sim' and (d / 'bag').exists():
                continue
            subprocess.run([str(executable_path('dkmpc_model', exe)), *map(str, a)], check=True, cwd=d)
    return str(d / 'deep.npz')


def main(argv=None):
    ap = argparse.ArgumentParser(prog='bench soak', description=__doc__.split('\n\n')[0])
    ap.add_argument('--model', default=None, help='DK-MPC model (default: runs/cache/*/dkmpc.npz, else a small one '
                    'trained into runs/bench-soak/)')
    ap.add_argument('--sim-hours', type=float, default=1.0)
    ap.add_argument('--rtf', type=float, default=10.0)
    ap.add_argument('--out', default=None, help='folder for the bag and logs (default: a temporary one)')
    ap.add_argument('--json', default=None, help='also write the report here')
    ap.add_argument('--mpc-fifo-priority', type=int, default=0,
                    help='run the mpc under chrt -f N (SCHED_FIFO real-time priority, 1-99; 0: the default scheduler)')
    ap.add_argument('--mpc-cpu', type=int, default=None,
                    help='run the mpc alone on this core and every other process of the graph on the others '
                    '(taskset -c; default: the scheduler places them)')
    args = ap.parse_args(argv)
    cores = sorted(os.sched_getaffinity(0))
    if args.mpc_cpu is not None and (args.mpc_cpu not in cores or len(cores) < 2):
        raise SystemExit(f'soak: --mpc-cpu {args.mpc_cpu}: needs one of the cores {cores} and another to spare')
    args.model = args.model or default_model()
    import graph_bags

    from dkmpc_ros.processes import Process, executable_path, loopback_env
    out = Path(args.out or tempfile.mkdtemp(prefix='dkmpc-soak-'))
    out.mkdir(parents=True, exist_ok=True)
    env = loopback_env()
    lap_s = reference_csv(out / 'reference.csv')
    sim_s = args.sim_hours * 3600.0
    procs = {}

    def start(key, pkg, exe, *a):
        log = out / f'{key}.log'
        rt = ['chrt', '-f', str(args.mpc_fifo_priority)] if key == 'mpc' and args.mpc_fifo_priority else []
        if args.mpc_cpu is not None:
            mine = [args.mpc_cpu] if key == 'mpc' else [c for c in cores if c != args.mpc_cpu]
            rt = ['taskset', '-c', ','.join(map(str, mine)), *rt]
        procs[key] = Process([*rt, executable_path(pkg, exe), *a], log, env)

    sim_time = ['--ros-args', '-p', 'use_sim_time:=true']
    start('record', 'dkmpc_model', 'record', '-o', str(out / 'bag'), *TOPICS)
    start('sim', 'chordata_sim', 'sim', '--ros-args', '-p', f'real_time_factor:={args.rtf}', '-p',
          'tracker.dropout_rate:=0.0', '-p', 'seed:=1')
    start('encoder', 'dkmpc_model', 'encoder', *sim_time, '-p', f'model:={args.model}')
    start('mpc', 'dkmpc_controller', 'mpc', *sim_time, '-p', f'model:={args.model}')
    try:
        deadline = time.monotonic() + 120
        while not all(f'recording {topics.resolved(t)}' in procs['record'].output() for t in TOPICS):
            if time.monotonic() > deadline or not all(p.alive() for p in procs.values()):
                raise SystemExit('soak: the graph did not come up:\n' +
                                 '\n'.join(f'--- {k}\n{p.output()[-1500:]}' for k, p in procs.items()))
            time.sleep(0.2)
        start('reference', 'dkmpc_controller', 'reference', *sim_time, '-p',
              f'trajectory:={out / "reference.csv"}', '-p', 'repeat:=true', '-p', 'start_delay_s:=5.0')
        time.sleep(5.0)
        mem0 = {k: rss_mb(p.pid) for k, p in procs.items()}
        cpu0 = {k: cpu_s(p.pid) for k, p in procs.items()}
        wall0, t_run0 = time.monotonic(), time.time_ns()
        print(f'soak: running {sim_s:.0f} s of simulated time at real-time factor {args.rtf:g} '
              f'(reference lap {lap_s:.0f} s); logs and bag in {out}', flush=True)
        # the graph runs on its own; the wall time it should take, plus what falling behind costs (measured
        # afterwards from the bag's stamps)
        time.sleep(sim_s / args.rtf)
        wall, t_run1 = time.monotonic() - wall0, time.time_ns()
        mem1 = {k: rss_mb(p.pid) for k, p in procs.items()}
        # a process near 100 % of a core is what limits the rate it holds
        cpu = {k: round(100.0 * (cpu_s(p.pid) - cpu0[k]) / wall, 1) for k, p in procs.items()}
        load = os.getloadavg()
        alive = {k: p.alive() for k, p in procs.items()}
    finally:
        for key in ('reference', 'mpc', 'encoder', 'record', 'sim'):
            if key in procs:
                procs[key].stop(timeout=30)
    # what the recorder heard during the run (log time), not the start-up before it
    bag = {k: [h for h in v if t_run0 <= h.log_ns <= t_run1] for k, v in graph_bags.read_bag(out / 'bag').items()}
    report = analyse(bag, wall, args, mem0, mem1, alive)
    report.update(cpu_percent_of_a_core=cpu, load_average_1_5_15=[round(x, 2) for x in load],
                  cores=os.cpu_count())
    text = json.dumps(report, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text)
    return 0


def analyse(bag, wall, args, mem0, mem1, alive):
    from dkmpc_controller.status import Status
    tips = sorted({h.stamp_ns for h in bag.get(topics.resolved(topics.TIP), [])})
    t = np.array(tips, dtype=np.int64)
    gaps = np.diff(t) * 1e-9
    lost_tips = int(np.sum(np.round(gaps / TRACKER_PERIOD_S) - 1)) if len(gaps) else 0
    status = bag.get(topics.resolved(topics.STATUS), [])
    st_t = np.array([h.stamp_ns for h in status]) * 1e-9
    words = {}
    for h in status:
        w = Status.parse(h.msg.qp_status).word
        words[w] = words.get(w, 0) + 1
    planning = np.array([Status.parse(h.msg.qp_status).planning for h in status], dtype=bool)
    steps_ms = np.array([h.msg.step_time_s for h in status]) * 1e3
    sim_span = (t[-1] - t[0]) * 1e-9 if len(t) > 1 else 0.0
    windows = []
    for k in range(int(np.ceil(sim_span / 600.0))):
        lo = t[0] * 1e-9 + 600.0 * k
        sel = planning & (st_t >= lo) & (st_t < lo + 600.0)
        if sel.any():
            windows.append(round(float(np.percentile(steps_ms[sel], 99)), 2))
    cmds = bag.get(topics.resolved(topics.PRESSURE_CMD), [])
    cmd_wall = (cmds[-1].log_ns - cmds[0].log_ns) * 1e-9 if len(cmds) > 1 else 0.0
    states = bag.get(topics.resolved(topics.PRESSURE_STATE), [])
    return {
        'sim_time_s': round(sim_span, 1), 'wall_s': round(wall, 1),
        'real_time_factor_held': round(sim_span / wall, 2) if wall else None, 'target_rtf': args.rtf,
        'mpc_cpu': args.mpc_cpu, 'mpc_fifo_priority': args.mpc_fifo_priority,
        'commands_per_sim_s': round(len(cmds) / sim_span, 2) if sim_span else None,
        'commands_per_wall_s': round(len(cmds) / cmd_wall, 1) if cmd_wall else None,
        'step_p99_ms': round(float(np.percentile(steps_ms[planning], 99)), 2) if planning.any() else None,
        'step_p50_ms': round(float(np.percentile(steps_ms[planning], 50)), 2) if planning.any() else None,
        'step_p99_ms_per_10min': windows,
        'memory_mb_start': {k: round(v, 1) for k, v in mem0.items()},
        'memory_mb_end': {k: round(v, 1) for k, v in mem1.items()},
        'alive_at_end': alive,
        'recorded': {'tips': len(tips), 'commands': len(cmds), 'states': len(states), 'status': len(status)},
        'recorder_lost_tips': lost_tips,
        'status_words': words,
        'fallbacks': words.get('fallback', 0), 'vents': words.get('vent', 0),
        'sim_vented_states': int(sum(h.msg.vented for h in states[len(states) // 100:])),
    }


if __name__ == '__main__':
    sys.exit(main())
