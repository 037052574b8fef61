"""benchmarks/bench_data.py: its pure logic (lengths, cache folders, the minutes-for-1-mm answer).

No training, no evaluate: the bench itself is checked with `./dkmpc bench data --quick`.
"""
import pytest

import dkmpc_testing


@pytest.fixture(scope='module')
def bdata():
    return dkmpc_testing.load_benchmark('data')


def point(signal, minutes, seed, o_mm):
    return {'row': f'{signal} {minutes}', 'signal': signal, 'minutes': minutes, 'seed': seed,
            'cells': {} if o_mm is None else {'O': o_mm}, 'failed': {}}


def test_lengths_and_cache_folders(bdata):
    assert bdata.tuples_of(5) == 6000 and bdata.tuples_of(76) == 91200
    assert bdata.tuples_of(38) == 45607                       # the paper's count, not 45600
    assert bdata.point_dir('random', 38, 0).name == 'seed0-n45607'          # the demo's bag, reused
    assert bdata.point_dir('multisine', 38, 0).name == 'multisine-38min-seed0'
    assert bdata.point_dir('random', 0.5, 1).name == 'random-0.5min-seed1'


def test_minutes_for_one_mm_needs_every_seed_of_a_length(bdata):
    rows = [point('random', 5, 0, 1.6), point('random', 10, 0, 0.98), point('random', 10, 1, 1.02),
            point('random', 20, 0, 0.9), point('random', 20, 1, 0.95),
            point('mix', 5, 0, 0.99), point('mix', 10, 0, None),
            point('multisine', 5, 0, 2.0)]
    found = bdata.minutes_for(rows)
    assert found == {'random': 20, 'mix': 5, 'multisine': None}
    lines = bdata.answer_lines(found)
    assert lines[0] == 'random: 20 min of excitation for "O" within 1 mm'
    assert lines[2] == 'multisine: no collection on the curve reached 1 mm on "O"'


def test_the_curve_averages_the_seeds_in_order_of_length(bdata):
    rows = [point('random', 20, 0, 1.0), point('random', 5, 0, 3.0), point('random', 20, 1, 2.0),
            point('random', 10, 0, None)]
    assert bdata.mean_over_seeds(rows, 'O') == {'random': ([5, 20], [3.0, 1.5])}
