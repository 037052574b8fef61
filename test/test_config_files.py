"""Every installed config/*.yaml against its node's settings dataclass: no unknown key, defaults equal.

A defaults file (sim.yaml, mpc.yaml, ...) must hold the dataclass's own defaults, so a default lives
in one place; an overlay (kmpc.yaml) must name known parameters with valid values.
"""
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory

from chordata_driver.settings import TrackerSettings, ValveSettings
from chordata_sim.config import SimConfig
from chordata_sim.sim_node import SimNodeSettings
from dkmpc_controller.settings import MpcNodeSettings, ReferenceSettings
from dkmpc_model.encoder_node import EncoderSettings
from dkmpc_model.excitation import ExciteSettings
from dkmpc_ros.params_files import read_params_file
from dkmpc_ros.settings import check_value, leaves, unknown_error

ROOT = Path(__file__).resolve().parents[1]
# file -> (node name, settings classes, defaults file?)
FILES = {
    'chordata_sim/config/sim.yaml': ('chordata_sim', [SimNodeSettings, SimConfig], True),
    'chordata_driver/config/tracker.yaml': ('tracker', [TrackerSettings], True),
    'chordata_driver/config/valves.yaml': ('valves', [ValveSettings], True),
    'dkmpc_model/config/encoder.yaml': ('encoder', [EncoderSettings], True),
    'dkmpc_model/config/excite.yaml': ('excite', [ExciteSettings], True),
    'dkmpc_controller/config/mpc.yaml': ('mpc', [MpcNodeSettings], True),
    'dkmpc_controller/config/kmpc.yaml': ('mpc', [MpcNodeSettings], False),
    'dkmpc_controller/config/paper_state.yaml': ('mpc', [MpcNodeSettings], False),
    'dkmpc_controller/config/reference.yaml': ('reference', [ReferenceSettings], True),
}


def test_every_config_file_is_checked():
    found = {str(p.relative_to(ROOT / 'src')) for p in ROOT.glob('src/*/config/*.yaml')}
    assert found == set(FILES)


@pytest.mark.parametrize('rel', sorted(FILES))
def test_config_file_matches_its_settings(rel):
    node, classes, is_defaults = FILES[rel]
    pkg = rel.split('/')[0]
    installed = Path(get_package_share_directory(pkg)) / 'config' / Path(rel).name
    assert installed.read_text() == (ROOT / 'src' / rel).read_text(), f'{installed} is stale: ./dkmpc build'
    values = read_params_file(ROOT / 'src' / rel, node)
    by_name = {leaf.name: (leaf, leaf.get(cls())) for cls in classes for leaf in leaves(cls)}
    unknown = set(values) - set(by_name)
    assert not unknown, str(unknown_error(unknown, by_name, rel))
    for name, value in values.items():
        leaf, default = by_name[name]
        checked = check_value(name, leaf.meta, value)
        if is_defaults:
            assert checked == default, f'{rel}: {name} = {value!r}, the dataclass default is {default!r}'
