"""A training bag from the simulator, in-process: what `ros2 run dkmpc_model collect_sim` writes.

Steps the chordata_sim core (no ROS graph) with the same excitation as `excite`, and writes the
bag a live recording (`sim` + `excite` + `record`) would give: the same topics and types, header
stamps and log times:
  * /chordata/tip (PointStamped, frame chordata_base): stamp = measurement time, log time =
    delivery time (stamp + tracker latency); dropped frames are absent, as live;
  * /chordata/pressure_cmd (PressureCommand): one every 1/rate_hz s, stamp = log time = the time
    it takes effect; the excitation starts at a random phase of the tracker frame (a live
    excite node is not synchronised to the tracker); at the end the final pressure;
  * /chordata/pressure_state (PressureState): measured pressures and setpoints once per tracker
    period (or --state-rate-hz), vented and status as the `sim` node reports them.
Stamps are the wall-clock time at the start plus the simulation time.  It stops as soon as the
bag holds N tuples usable by loading.load_bags (alignment.TupleCounter: the same rule).  The
command line is collect_sim_cli.py.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from dkmpc_common import conversions as cv
from dkmpc_common import topics

from . import bag_io
from . import message_fields as mf
from .alignment import TupleCounter
from .excitation import Excitation, ExcitationConfig, ExcitationError, ExciteSettings

# the names a live recording in the root namespace gives them
TIP, CMD, STATE = (topics.resolved(t) for t in (topics.TIP, topics.PRESSURE_CMD, topics.PRESSURE_STATE))
NS = 1_000_000_000


def default_excite_yaml():
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('dkmpc_model')) / 'config' / 'excite.yaml'
    except Exception:   # noqa: BLE001 - not installed: the built-in defaults
        return None


def load_excite_config(path) -> ExcitationConfig:
    """ExcitationConfig from an excite parameter file (``excite: ros__parameters:``) or a plain mapping."""
    from dkmpc_common.params_files import read_params_file
    from dkmpc_common.settings import SettingsError, from_flat
    if path is None:
        return ExcitationConfig()
    try:
        settings = from_flat(ExciteSettings, read_params_file(path, 'excite', plain_ok=True), str(path))
    except SettingsError as err:
        raise ExcitationError(str(err)) from None
    return ExcitationConfig.from_dict(settings.excitation_config().to_dict(), where=str(path))


def _phase(want_ns, period_ns, substep_ns):
    """A phase in (0, period) near ``want_ns``, on the integrator's step grid when one fits
    (stepping to off-grid times costs the simulator extra partial steps)."""
    k = round(want_ns / substep_ns)
    k = min(max(k, 1), period_ns // substep_ns - (1 if period_ns % substep_ns == 0 else 0))
    if 0 < k * substep_ns < period_ns:
        return int(k * substep_ns)
    return int(want_ns)


def collect(out, tuples, seed=0, storage='mcap', excitation: ExcitationConfig | None = None,
            sim_config=None, state_rate_hz=None, start_ns=None, progress=True,
            topics=(TIP, CMD, STATE), plant='pcc'):
    """Write the bag; returns a dict of counts (tuples, messages, sim seconds, wall seconds)."""
    from chordata_sim.simulator import Simulator
    from dkmpc_model.progress import bar as progress_bar

    if tuples < 1:
        raise ValueError(f'--tuples must be >= 1, got {tuples}')
    if state_rate_hz is not None and not state_rate_hz > 0:
        raise ValueError(f'--state-rate-hz must be > 0, got {state_rate_hz}')
    exc_cfg = ExcitationConfig.from_dict({**(excitation or ExcitationConfig()).to_dict(), 'seed': int(seed)})
    sim = Simulator(sim_config, seed=int(seed), plant=plant)
    if exc_cfg.n_channels != sim.n_channels:
        raise ExcitationError(f'the excitation drives {exc_cfg.n_channels} channels, the simulator has '
                              f'{sim.n_channels}')
    exc = Excitation(exc_cfg)
    tip_topic, cmd_topic, state_topic = topics
    ts = bag_io.typestore()
    t0 = int(time.time_ns() if start_ns is None else start_ns)
    period_ns = int(round(sim.tracker_period * NS))
    rng = np.random.default_rng([int(seed), 7])
    cmd_dt = int(round(exc.period * NS))
    next_cmd = _phase(rng.uniform(0.1, 0.9) * period_ns, period_ns,
                      int(round(sim.config.integrator.substep_s * NS)))   # phase of the excitation
    state_dt = period_ns if state_rate_hz is None else int(round(NS / state_rate_hz))
    status = 'vented: no command yet'
    next_state = 0
    counter = TupleCounter(period_ns)
    qos = {tip_topic: [bag_io.qos_profile(reliable=False, depth=10)],
           cmd_topic: [bag_io.qos_profile(reliable=True, depth=10)],
           state_topic: [bag_io.qos_profile(reliable=False, depth=10)]}
    wall = time.perf_counter()
    k = 0
    with bag_io.BagWriter(out, storage, ts=ts, qos=qos) as w:
        w.set_custom_data('dkmpc.collect_sim', json.dumps(
            {'tuples': int(tuples), 'seed': int(seed), 'state_period_s': state_dt / NS,
             'excitation': exc_cfg.to_dict(), 'plant': plant}, sort_keys=True))
        for topic, typ in ((tip_topic, mf.TIP_TYPE), (cmd_topic, mf.COMMAND_TYPE), (state_topic, mf.STATE_TYPE)):
            w.connection(topic, typ)
        bar = progress_bar(int(tuples), 'collect_sim', unit='tuple', enabled=progress, mininterval=0.5)
        now = 0
        try:
            while counter.n < tuples:
                target = min(next_cmd, next_state)
                if target > now:
                    samples = sim.advance((target - now) / NS)
                    for s in samples:                           # delivered in (now, target]
                        st = int(round(s.stamp * NS))
                        w.write(tip_topic, mf.TIP_TYPE, cv.point_stamped(s.position, t0 + st, 'chordata_base', types=ts.types),
                                t0 + int(round(s.available * NS)))
                        before = counter.n
                        counter.sample(st)
                        if counter.n > before:
                            bar.update(1)
                        if counter.n >= tuples:
                            break
                    now = target
                    if counter.n >= tuples:
                        break
                if next_cmd == now:
                    want = exc.command(k)
                    applied = sim.command(want)
                    n_clamped = int(np.sum(applied != want))
                    status = f'ok (clamped {n_clamped} channels)' if n_clamped else 'ok'
                    w.write(cmd_topic, mf.COMMAND_TYPE, cv.pressure_command(applied, t0 + now, types=ts.types), t0 + now)
                    counter.command(now)
                    k += 1
                    next_cmd += cmd_dt
                if next_state == now:
                    w.write(state_topic, mf.STATE_TYPE,
                            cv.pressure_state(sim.pressures_kpa(), sim.setpoints_kpa(), t0 + now, k == 0, status, types=ts.types),
                            t0 + now)
                    next_state += state_dt
            # the end of a run: the final pressure, as the excite node leaves it
            applied = sim.command(exc.final())
            w.write(cmd_topic, mf.COMMAND_TYPE, cv.pressure_command(applied, t0 + now, types=ts.types), t0 + now)
        finally:
            bar.close()
        counts = dict(w.counts)
    return dict(tuples=counter.n, messages=counts, commands=k + 1, sim_s=now / NS,
                wall_s=time.perf_counter() - wall, dropouts=int(sim.stats['dropouts']))
