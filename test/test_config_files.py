"""Every installed config/*.yaml against its node's settings dataclass.

A defaults file (sim.yaml, mpc.yaml, ...) is the output of tools/gen_config.py, byte for byte: every
parameter of the node with the dataclass's default, so a default lives in one place; it loads, through
rcl itself, under any namespace.  An overlay (kmpc.yaml) is hand-written and must name known
parameters with valid values.
"""
import importlib.util
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory

from dkmpc_common.params_files import read_params_file
from dkmpc_common.settings import check_value, leaves, unknown_error
from dkmpc_controller.settings import MPCNodeSettings

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location('gen_config', ROOT / 'tools' / 'gen_config.py')
gen_config = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen_config)

DEFAULTS = gen_config.defaults_files()          # file -> (node name, settings classes, header)
OVERLAYS = {                                    # file -> (node name, settings classes)
    'dkmpc_controller/config/kmpc.yaml': ('mpc', [MPCNodeSettings]),
    'dkmpc_controller/config/paper_state.yaml': ('mpc', [MPCNodeSettings]),
}
FILES = {**{rel: (node, classes, True) for rel, (node, classes, _) in DEFAULTS.items()},
         **{rel: (node, classes, False) for rel, (node, classes) in OVERLAYS.items()}}


def test_every_config_file_is_checked():
    found = {str(p.relative_to(ROOT / 'src')) for p in ROOT.glob('src/*/config/*.yaml')}
    assert found == set(FILES)


def test_the_defaults_files_are_the_generated_ones():
    stale = [rel for rel, text in gen_config.generated().items() if (ROOT / 'src' / rel).read_text() != text]
    assert not stale, f'{", ".join(stale)}: not what the dataclasses give: {gen_config.COMMAND}'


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
    if is_defaults:     # complete: every parameter with a default is in the file
        missing = ({n for n, (_, default) in by_name.items() if default is not None} - set(values)
                   - set(gen_config.COMMENTED.get(rel, ())))
        assert not missing, f'{rel} lacks {sorted(missing)}: {gen_config.COMMAND}'


@pytest.mark.parametrize('namespace', ['/', '/arm2'])
@pytest.mark.parametrize('rel', sorted(FILES))
def test_rcl_loads_the_file_under_a_namespace(rel, namespace):
    """What rclpy gives the node (named as in the launch files) from --params-file: the file's values, as
    typed by the settings (rcl reads the YAML, not PyYAML), also pushed into a namespace."""
    import rclpy
    node_name, classes, _ = FILES[rel]
    path = ROOT / 'src' / rel
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(path)], context=context)
    try:
        node = rclpy.create_node(node_name, namespace=namespace, context=context)
        try:
            got = {name: p.value for name, p in node._parameter_overrides.items()}
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    want = read_params_file(path, node_name)
    by_name = {leaf.name: leaf for cls in classes for leaf in leaves(cls)}
    empty = {n for n, v in want.items() if v == []}       # rcl cannot type an empty list: it arrives unset
    assert set(got) | empty == set(want), f'{rel} under {namespace}: rcl gave {sorted(got)}'
    for name, value in got.items():
        if name in empty:
            continue
        value = value.tolist() if hasattr(value, 'tolist') else value
        expected = check_value(name, by_name[name].meta, want[name])
        assert value == expected and _types(value) == _types(expected), f'{rel}: rcl gave {name} = {value!r}'


def _types(value):
    return [type(v) for v in value] if isinstance(value, list) else type(value)
