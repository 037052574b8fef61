"""benchmarks/bench_plants.py: its pure logic (rows' cells, the K-MPC / DK-MPC ratios, the table).

No training, no evaluate: the bench itself is checked with `./dkmpc bench plants --quick`.
"""
import pytest

import dkmpc_testing


@pytest.fixture(scope='module')
def bp():
    return dkmpc_testing.load_benchmark('plants')


def row(trained, plant, kind, avg, circ):
    return {'row': f'{trained}->{plant} {kind}', 'trained_on': trained, 'plant': plant, 'kind': kind,
            'cells': {'letters_avg': avg, 'circle_0.10': circ}, 'failed': {}}


def test_ratios_per_training_and_plant(bp):
    rows = [row('pcc', 'pcc', 'deep', 1.0, 2.0), row('pcc', 'pcc', 'rbf', 3.0, 3.0),
            row('pcc', 'rod', 'deep', 2.0, 4.0), row('pcc', 'rod', 'rbf', 5.0, 6.0), row('rod', 'rod', 'deep', 1.0, 1.0)]
    rat = bp.ratios(rows)
    assert rat == {'pcc->pcc': {'letters_avg': 3.0, 'circle_0.10': 1.5}, 'pcc->rod': {'letters_avg': 2.5, 'circle_0.10': 1.5}}
    lines = bp.ratio_lines(rat, markdown=True)
    assert lines[0].startswith('| trained->plant | OTHU avg | circ 100 | ovs |') and '| 2.50 | 1.50 | - |' in lines[-1]


def test_the_table_marks_failed_and_missing_cells(bp):
    r = row('rod', 'pcc', 'deep', 1.234, 2.0)
    r['failed'] = {'steps': 'evaluate exit 1'}
    expected = bp.bd.expected_cells(bp.EXPERIMENTS)
    head, body = bp.bd.table_lines([r], bp.COLUMNS, expected=expected)
    assert head.split()[:3] == ['row', '1-step', '10-step']
    cells = body.split()
    assert '1.23' in cells and 'FAIL' in cells        # the steps' cells
    assert bp.cache_dir('pcc', 0, 45607).name == 'seed0-n45607'          # the demo's cache, reused
    assert bp.cache_dir('rod', 0, 45607).name == 'rod-seed0-n45607'
