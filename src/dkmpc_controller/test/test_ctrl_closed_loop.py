"""Closed-loop regression on the simulator: DK-MPC tracks "O" with a small model trained here.

The model: 8,000 tuples from `collect_sim` (seed 3) and the paper's deep Koopman network
trained for 20 epochs (about 25 s on one core in all).  Measured with the default controller
settings on simulator seeds 0-3 (2026-12-13): mean error 0.93-1.21 mm with the integral
offset-free option (the default), 2.25-2.35 mm without it.  The thresholds leave room for
training that differs across machines: 2.0 mm (default) and 3.5 mm (no offset-free option);
an unstable or badly tuned controller gives tens of mm here.
"""
import subprocess
import sys

import numpy as np
import pytest

from dkmpc_controller.closed_loop import run_closed_loop
from dkmpc_controller.mpc import MPCConfig
from dkmpc_controller.references import make_trajectory


def _run(pkg_exe, module, args, cwd):
    import dkmpc_testing
    try:
        cmd = [str(dkmpc_testing.executable_path('dkmpc_model', pkg_exe))]
    except FileNotFoundError:
        cmd = [sys.executable, '-m', module]
    res = subprocess.run(cmd + args, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, f'{cmd + args} failed:\n{res.stdout}\n{res.stderr}'


@pytest.fixture(scope='module')
def small_deep_model(tmp_path_factory):
    from dkmpc_model.artifact import load_model
    d = tmp_path_factory.mktemp('ctrl_closed_loop')
    _run('collect_sim', 'dkmpc_model.collect_sim',
         ['--tuples', '8000', '--out', str(d / 'bag'), '--seed', '3', '--no-progress'], d)
    _run('train', 'dkmpc_model.train_cli',
         [str(d / 'bag'), '--kind', 'deep', '--out', str(d / 'dk.npz'), '--no-progress', '--epochs', '20',
          '--time-limit', '120', '--threads', '1'], d)
    return load_model(str(d / 'dk.npz'))


def test_dkmpc_tracks_O_on_the_simulator(small_deep_model):
    m = small_deep_model
    assert m.kind == 'deep'
    traj = make_trajectory('O')
    res = run_closed_loop(m, traj, MPCConfig(), seed=0)
    met = res.metrics()
    assert met['samples'] > 0.9 * len(traj[0])            # the tracker's samples over the whole path
    assert met['fallbacks'] == 0
    assert np.all((res.u >= 0.0) & (res.u <= 40.0))
    assert met['mean_error_mm'] < 2.0, met
    plain = run_closed_loop(m, traj, MPCConfig(offset_free='none'), seed=0).metrics()
    assert plain['mean_error_mm'] < 3.5, plain
    # the same seed gives the same run (the simulator and the controller are deterministic)
    again = run_closed_loop(m, traj, MPCConfig(), seed=0).metrics()
    assert again['mean_error_mm'] == pytest.approx(met['mean_error_mm'], rel=1e-9)
