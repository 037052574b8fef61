"""benchmarks/bench_dynamics.py: its pure logic (cells, table, ratios) and its variants' options.

No training, no evaluate: the bench itself is checked with `./dkmpc bench dynamics --quick`.
"""
import pytest

import dkmpc_testing


@pytest.fixture(scope='module')
def bd():
    return dkmpc_testing.load_benchmark('dynamics')


def ev(traj, mean, **kw):
    return dict(trajectory=traj, mean_error_mm=mean, step_p50_us=kw.pop('p50', 500.0),
                step_p99_us=kw.pop('p99', 900.0), **kw)


def full_row(bd, variant, kind, fast):
    exps = {'letters': [ev('O', 2.0, p50=400.0, p99=800.0), ev('T', 3.0), ev('H', 4.0), ev('U', 5.0)],
            'fast_0.05': [ev('circle', fast), ev('figure8', fast * 2)],
            'fast_0.10': [ev('circle', fast * 3), ev('figure8', fast * 4)],
            'steps': [ev('steps', 9.0, overshoot_mm=1.5, overshoot_max_mm=2.5, rise_s=0.4, settle_s=None)],
            'payload': [ev('O', 6.0)]}
    cells = bd.cells_of({'train_seconds': 240.3}, {'one_step_rmse_mm': 0.5, 'n_step_rmse_mm': 3.25}, exps)
    return {'row': f'{variant}-{kind}', 'variant': variant, 'kind': kind, 'cells': cells, 'failed': {}}


def test_cells_from_the_reports(bd):
    c = full_row(bd, 'h2', 'deep', 1.0)['cells']
    assert set(c) == {k for k, _, _ in bd.COLUMNS}           # every column filled by a full run
    assert c['letters_avg'] == pytest.approx(3.5)
    assert (c['step_p50_us'], c['step_p99_us']) == (400.0, 800.0)     # from the O run
    assert c['circle_0.10'] == 3.0 and c['figure8_0.05'] == 2.0
    assert c['settle_s'] == bd.NEVER and c['payload_O'] == 6.0 and c['pred10_mm'] == 3.25


def test_letters_average_only_over_all_four(bd):
    c = bd.cells_of(experiments={'letters': [ev('O', 2.0)]})
    assert c['O'] == 2.0 and 'letters_avg' not in c and 'T' not in c


def test_table_marks_failures_and_what_was_not_run(bd):
    ok = full_row(bd, 'paper', 'deep', 1.0)
    no_train = {'row': 'paper-rbf', 'variant': 'paper', 'kind': 'rbf', 'cells': {}, 'failed': {'train': 'x'}}
    quick = {'row': 'h2-deep', 'variant': 'h2', 'kind': 'deep', 'failed': {'steps': 'boom'},
             'cells': bd.cells_of({'train_seconds': 1.0}, None, {'letters': [ev('O', 2.0)]})}
    expected = bd.expected_cells(bd.QUICK_EXPERIMENTS)
    assert 'O' in expected and 'T' not in expected and 'circle_0.05' not in expected
    lines = bd.table_lines([ok, no_train, quick], expected=expected)
    assert len({len(ln) for ln in lines}) == 1                # aligned
    assert lines[1].split()[0] == 'paper-deep' and ' never ' in lines[1]
    cols = [k for k, _, _ in bd.COLUMNS]
    cell = lambda line, key: bd.cell_text(line, key, 2, expected)
    assert all(cell(no_train, k) == ('FAIL' if k in expected else '-') for k in cols)
    assert cell(quick, 'overshoot_mm') == 'FAIL' and cell(quick, 'T') == '-' and cell(quick, 'pred1_mm') == '-'
    assert cell(quick, 'O') == '2.00'
    md = bd.table_lines([ok], markdown=True)
    assert md[0].count('|') == len(bd.COLUMNS) + 2 and md[1].startswith('|---|')


def test_ratio_is_kmpc_over_dkmpc_per_variant(bd):
    rows = [full_row(bd, 'h2', 'deep', 1.0), full_row(bd, 'h2', 'rbf', 5.0), full_row(bd, 'paper', 'deep', 1.0)]
    rat = bd.ratios(rows)
    assert set(rat) == {'h2'}                                  # paper has no K-MPC row
    assert rat['h2'] == {k: pytest.approx(5.0) for k in ('circle_0.05', 'figure8_0.05', 'circle_0.10',
                                                          'figure8_0.10')}
    assert bd.ratio_lines(rat)[1].split() == ['h2', '5.00', '5.00', '5.00', '5.00']


def test_variants_are_train_options_and_controller_settings(bd):
    from dkmpc_controller.settings import MPCNodeSettings
    from dkmpc_model.train_cli import build_parser, state_choice
    fields = set(MPCNodeSettings.__dataclass_fields__)
    for name, v in bd.VARIANTS.items():
        args = build_parser().parse_args(['BAG', '--out', 'M.npz', *v['train']])
        state_choice(args)                                     # refuses contradictory state options
        for kind in bd.KINDS:
            assert isinstance(v[kind]['sets'], list), (name, kind)
            assert {s.split('=', 1)[0] for s in v[kind]['sets']} <= fields, (name, kind)
    assert set(bd.QUICK_VARIANTS) <= set(bd.VARIANTS)
