"""README "The defaults that protect the arm": the table equals what the code ships.

Each row's value is the settings dataclass's default and the installed config/*.yaml's value (where
the yaml has the parameter); the QoS rows are the profiles of dkmpc_ros/qos.py; the units row is what
the tracker's code does with a frame.  Each row names tests that exist, and `./dkmpc bench mutants`
has a default mutant for it whose tests are among them; every default mutant has a row.
"""
import re
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory

import dkmpc_testing
from chordata_driver.settings import TrackerSettings, ValveSettings
from dkmpc_common.params_files import read_params_file
from dkmpc_common.settings import check_value, leaves
from dkmpc_controller.settings import MPCNodeSettings, ReferenceSettings

ROOT = Path(__file__).resolve().parents[1]
HEADER = '| default | value | unit | protects | pinned by |'
NODES = {                     # node -> (settings, package, shipped yaml)
    'valves': (ValveSettings, 'chordata_driver', 'valves.yaml'),
    'tracker': (TrackerSettings, 'chordata_driver', 'tracker.yaml'),
    'mpc': (MPCNodeSettings, 'dkmpc_controller', 'mpc.yaml'),
    'reference': (ReferenceSettings, 'dkmpc_controller', 'reference.yaml'),
}
UNITS = 'mm from libMTC, m over UDP and on `/chordata/tip`'


def table_rows():
    lines = (ROOT / 'README.md').read_text().splitlines()
    start = lines.index(HEADER) + 2
    rows = []
    for line in lines[start:]:
        if not line.startswith('|'):
            break
        cells = [c.strip() for c in line.strip('|').split(' | ')]
        assert len(cells) == 5, line
        node, name = re.fullmatch(r'`([\w]+)` `([\w.]+)`', cells[0]).groups()
        rows.append(dict(node=node, name=name, value=cells[1], unit=cells[2],
                         tests=re.findall(r'`([^`]+::[^`]+)`', cells[4])))
    return rows


ROWS = table_rows()


def row_id(r):
    return f'{r["node"]}.{r["name"]}'


def describe(profile):
    from rclpy.qos import ReliabilityPolicy
    word = 'reliable' if profile.reliability == ReliabilityPolicy.RELIABLE else 'best effort'
    return f'{word}, keep last {profile.depth}'


def shipped_units():
    """What the tracker's code does with a frame: UDP values are metres, a backend frame is millimetres."""
    from chordata_driver.rigid_transform import RigidTransform
    from chordata_driver.tracker_core import ClockMapper, TrackerCore
    from chordata_driver.udp_backend import parse_datagram
    frame = parse_datagram(b'0 0 0 0.4')
    tip = TrackerCore(RigidTransform([0, 0, 0], [0, 0, 0, 1]), ClockMapper('device')).process(frame, 0.0)
    udp_m = frame.position_mm[2] == pytest.approx(400.0) and tip.position_m[2] == pytest.approx(0.4)
    return UNITS if udp_m else 'not what the table says'


def test_the_table_is_there_and_names_every_kind():
    assert {r['node'] for r in ROWS} == set(NODES) | {'qos'}
    assert len(ROWS) == len({row_id(r) for r in ROWS}), 'a default listed twice'


@pytest.mark.parametrize('row', ROWS, ids=row_id)
def test_the_value_is_what_the_dataclass_and_the_shipped_yaml_hold(row):
    if row['node'] == 'qos':
        from dkmpc_ros import qos
        assert row['value'] == describe(getattr(qos, row['name']))
        return
    if row['name'] == 'units':
        assert row['value'] == shipped_units()
        return
    cls, pkg, yaml_name = NODES[row['node']]
    leaf = {leaf.name: leaf for leaf in leaves(cls)}[row['name']]
    value = check_value(row['name'], leaf.meta, yaml.safe_load(row['value'].strip('`')))
    assert value == leaf.get(cls()), f'README {row_id(row)} = {value!r}, the dataclass default is {leaf.get(cls())!r}'
    assert row['unit'] == leaf.meta.get('unit', ''), f'README {row_id(row)}: unit {row["unit"]!r}'
    installed = Path(get_package_share_directory(pkg)) / 'config' / yaml_name
    in_yaml = read_params_file(installed, row['node'])
    if row['name'] in in_yaml:
        assert check_value(row['name'], leaf.meta, in_yaml[row['name']]) == value, f'{installed}: {row["name"]}'


def defines_test(path, name):
    text = path.read_text()
    *cls, fn = name.split('::')
    return all(re.search(rf'^\s*class {c}\b', text, re.M) for c in cls) and re.search(rf'^\s*def {fn}\(', text, re.M)


@pytest.mark.parametrize('row', ROWS, ids=row_id)
def test_the_pinning_tests_exist(row):
    assert row['tests'], f'{row_id(row)} names no test'
    for t in row['tests']:
        path, name = t.split('::', 1)
        assert (ROOT / path).is_file(), t
        assert defines_test(ROOT / path, name), f'{t}: no such test'


def default_mutants():
    return dkmpc_testing.load_benchmark('mutants').DEFAULT_MUTANTS


def covers(mutant, row):
    """The mutant changes this row's default: its name says `node: name` (qos: `(NAME)`)."""
    if row['node'] == 'qos':
        return f'({row["name"]})' in mutant.name
    return re.search(rf'default {row["node"]}: {re.escape(row["name"])}\b', mutant.name) is not None


def test_every_default_has_a_mutant_killed_by_its_tests_and_every_default_mutant_a_row():
    mutants = default_mutants()
    for row in ROWS:
        mine = [m for m in mutants if covers(m, row)]
        assert mine, f'no default mutant for {row_id(row)}'
        for m in mine:
            assert set(m.tests) <= {t for r in ROWS if covers(m, r) for t in r['tests']}, \
                f'{m.name}: its tests {m.tests} are not the ones the table names'
    orphans = [m.name for m in mutants if not any(covers(m, r) for r in ROWS)]
    assert not orphans, f'default mutants without a row in the README table: {orphans}'


def test_the_mutants_change_code_and_yaml_together_where_the_yaml_has_the_default():
    """A default the shipped yaml sets is mutated in both: a mutant of the code alone would be caught
    by test_config_files.py, which is not the point."""
    by_file = {}
    for m in default_mutants():
        yamls = [p for p, _ in m.also if p.endswith('.yaml')]
        by_file[m.name] = yamls
        for p in yamls:
            assert (ROOT / p).is_file(), p
    for row in ROWS:
        if row['node'] not in NODES:
            continue
        cls, pkg, yaml_name = NODES[row['node']]
        in_yaml = row['name'] in read_params_file(ROOT / 'src' / pkg / 'config' / yaml_name, row['node'])
        for m in default_mutants():
            if covers(m, row):
                assert bool(by_file[m.name]) == in_yaml, f'{m.name}: yaml {by_file[m.name]}, {row["name"]} in ' \
                                                         f'{yaml_name}: {in_yaml}'

