"""A short closed loop on plant 'rod' (the Cosserat rod): the session's small DK-MPC model, trained on
the PCC plant, tracks "O" on the rod with no retuning (the sim-to-sim gap of `./dkmpc bench plants`).

Measured (2026-12-17, default controller settings, seed 0): mean error 1.21 mm on the rod (on the
PCC plant: 0.93-1.21 mm on seeds 0-3, test_ctrl_closed_loop.py).  The bound leaves room for
training that differs across machines; an unstable loop gives tens of mm.
"""
import json

import pytest

from dkmpc_controller.closed_loop_in_process import run_in_process
from dkmpc_controller.mpc import MPCConfig
from dkmpc_controller.trajectories import make_trajectory


def test_a_pcc_trained_dkmpc_tracks_O_on_the_rod(small_models):
    pytest.importorskip('elastica')
    from dkmpc_model.models.koopman_model import load_model
    m = load_model(str(small_models['deep']))
    traj = make_trajectory('O')
    met = run_in_process(m, traj, MPCConfig(), seed=0, plant='rod').metrics()
    assert met['samples'] > 0.9 * len(traj[0])
    assert met['fallbacks'] == 0
    assert met['mean_error_mm'] < 3.0, met


def test_evaluate_on_the_rod(small_models, tmp_path, capsys):
    pytest.importorskip('elastica')
    from dkmpc_controller import evaluate_cli
    csv = tmp_path / 'short.csv'
    csv.write_text('t,x,y,z\n0,0,0.01,0.4485\n2,0.01,0.0,0.4485\n')
    rows = {}
    for plant in ('rod', 'pcc'):
        assert evaluate_cli.main(['--model', str(small_models['deep']), '--trajectory', str(csv), '--settle', '0.5',
                                  '--plant', plant, '--out', str(tmp_path / plant), '--no-plots']) == 0
        rows[plant] = json.loads((tmp_path / plant / 'results.json').read_text())[0]
    assert rows['rod']['plant'] == 'rod' and rows['pcc']['plant'] == 'pcc'
    assert rows['rod']['mean_error_mm'] != rows['pcc']['mean_error_mm']        # another plant, another run
    assert rows['rod']['mean_error_mm'] < 5.0
