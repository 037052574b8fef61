"""collect_sim --plant rod: the same bag from the Cosserat-rod plant (only the mechanics differ)."""
import json

import numpy as np
import pytest
import yaml

from dkmpc_model.collect_sim_cli import main
from dkmpc_model.data.loading import load_bags


def test_collect_on_the_rod(tmp_path, capsys):
    pytest.importorskip('elastica')
    for plant in ('rod', 'pcc'):
        assert main(['--tuples', '120', '--out', str(tmp_path / plant), '--no-progress', '--seed', '4',
                     '--plant', plant]) == 0
        assert 'collect_sim: 120 tuples' in capsys.readouterr().err
    rod, pcc = load_bags(tmp_path / 'rod'), load_bags(tmp_path / 'pcc')
    assert rod.n_tuples == pcc.n_tuples == 120 and (rod.n_x, rod.n_u) == (3, 9)
    meta = yaml.safe_load((tmp_path / 'rod' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert json.loads(meta['custom_data']['dkmpc.collect_sim'])['plant'] == 'rod'
    x_rod = np.concatenate([s.x for s in rod.segments])
    x_pcc = np.concatenate([s.x for s in pcc.segments])
    assert np.ptp(x_rod[:, 0]) > 0.01                       # the excitation moves the rod ...
    assert 1e-4 < np.abs(x_rod - x_pcc).mean() < 0.01        # ... close to, not as, the PCC arm
