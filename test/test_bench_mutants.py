"""benchmarks/bench_mutants.py: every mutant still applies to the tree (no pytest run, no copy).

A mutant whose text no longer occurs exactly once would stop the bench at its turn; the default
mutants' texts are written by field_default from one value each, so this checks that rule too."""
from pathlib import Path

import pytest

import dkmpc_testing

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def bm():
    return dkmpc_testing.load_benchmark('mutants')


def test_field_default_writes_each_value_as_the_dataclass_and_the_yaml_do(bm):
    m = bm.field_default('valves: autostart false -> true', 'code.py', 'autostart', False, True, 'valves.yaml', ['t'])
    assert m.name == 'default valves: autostart false -> true' and m.tests == ['t']
    assert m.edits == [('autostart: bool = param(False,', 'autostart: bool = param(True,')]
    assert m.also == [('valves.yaml', [('autostart: false', 'autostart: true')])]
    m = bm.field_default('x', 'code.py', 'allowed_sources', ['127.0.0.1'], ['0.0.0.0/0'], 'tracker.yaml',
                         after=" 'who'")
    assert m.edits == [("allowed_sources: list = param(['127.0.0.1'], 'who'",
                        "allowed_sources: list = param(['0.0.0.0/0'], 'who'")]
    assert m.also == [('tracker.yaml', [('allowed_sources: [127.0.0.1]', 'allowed_sources: [0.0.0.0/0]')])]
    m = bm.field_default('x', 'code.py', 'template_index_base', 'auto', '1', 'tracker.yaml')
    assert m.also[0][1] == [('template_index_base: auto', "template_index_base: '1'")]


def test_every_mutant_applies_to_the_tree_once(bm):
    missing = []
    for m in bm.MUTANTS:
        for rel, edits in m.changes():
            text = (ROOT / rel).read_text()
            missing += [f'{m.name}: {old!r} occurs {text.count(old)} times in {rel}'
                        for old, _ in edits if text.count(old) != 1]
    assert not missing, '\n'.join(missing)
