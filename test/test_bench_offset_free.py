"""benchmarks/bench_offset_free.py: its pure logic (variants, figures, goals, table).

No evaluate runs here: the bench itself is checked with `./dkmpc bench offset_free --quick`.
"""
import numpy as np
import pytest

import dkmpc_testing


@pytest.fixture(scope='module')
def bo():
    return dkmpc_testing.load_benchmark('offset_free')


def test_variants_parse(bo):
    assert bo.parse_variant('base=') == ('base', [])
    assert bo.parse_variant('kf=offset_free=kalman') == ('kf', ['offset_free=kalman'])
    assert bo.parse_variant('x=horizon=20, q=[1, 2, 3],offset_free=none') == \
        ('x', ['horizon=20', 'q=[1, 2, 3]', 'offset_free=none'])
    for bad in ('base', '=horizon=3', 'x=horizon'):
        with pytest.raises(ValueError):
            bo.parse_variant(bad)


def row(label, traj, mean, **kw):
    return dict(label=label, trajectory=traj, mean_error_mm=mean, **kw)


def test_cells_goals_and_verdicts(bo):
    results = {
        'steps': [row('DK-MPC', 'steps', 2.0, overshoot_mm=2.5, settle_max_s=1.4, settle_true_max_s=None),
                  row('K-MPC', 'steps', 3.0, overshoot_mm=4.0, settle_max_s=0.8, settle_true_max_s=0.7)],
        'fast': [row('DK-MPC', 'circle', 1.2, speed_mps=0.1), row('DK-MPC', 'figure8', 1.7, speed_mps=0.1)],
        'letters': [row('DK-MPC', t, v) for t, v in zip('OTHU', (0.5, 0.7, 0.9, 1.3))],
        'plants': [row('DK-MPC', 'O', 1.0, plant_change='nominal', plant_label='nominal', ratio_mean_error=1.0),
                   row('DK-MPC', 'O', 1.6, plant_change='payload', plant_label='payload 0.2 kg',
                       ratio_mean_error=1.6)],
    }
    hold = {'mid': {'tip_offset': {'offset_measured_mm': 0.2, 'offset_true_mm': 2.9, 'distance_measured_mm': 0.45},
                    'nominal': {'offset_measured_mm': 0.1}}}
    c = bo.cells_of(results, 'DK-MPC', bo.hold_cells(hold))
    assert c['steps_overshoot_mm'] == 2.5 and c['steps_settle_true_max_s'] == bo.NEVER
    assert c['steps_settle_max_s'] == 1.4
    assert c['circle_0.1_mm'] == 1.2 and c['figure8_0.1_mm'] == 1.7
    assert c['letters_avg_mm'] == pytest.approx(0.85)
    assert c['plant_payload_O_mm'] == 1.6 and c['plant_payload_ratio'] == 1.6 and 'plant_nominal_ratio' not in c
    assert c['hold_mid_offset_measured_mm'] == 0.2 and c['hold_mid_offset_true_mm'] == 2.9
    goals = bo.goals_for(bo.plant_changes_of([results]), {'mid': (0.01, 0.01, 0.4485)})
    keys = [k for k, _, _ in goals]
    assert set(c) <= set(keys) and 'plant_payload_ratio' in keys
    c2 = dict(c, steps_overshoot_mm=3.5, steps_settle_true_max_s=0.9)
    rows = bo.table_rows({0: c, 1: c2}, [0, 1], goals)
    by = {r[0]: r for r in rows}
    assert by['60 mm steps: overshoot, mean over the steps (mm)'][1:] == ['2.50', '3.50', '3.00', '<= 3', '1/2 seeds']
    assert by['60 mm steps: worst settle into 1 mm, true tip (s)'][1:] == ['never', '0.90', 'never', '<= 1',
                                                                           '1/2 seeds']
    assert by['60 mm steps: worst settle into 1 mm, measured tip (s)'][-2:] == ['', '']   # reported, no goal
    assert by['O/T/H/U average (mm)'][-1] == 'not met'
    assert by['circle at 0.1 m/s (mm)'][-1] == 'met'
    assert by['plant payload 0.2 kg: O / nominal O'][-1] == 'not met'
    assert by['tip offset 3 mm, held mid (10, 10, 448.5) mm: measured offset (mm)'][-1] == 'met'
    assert by['tip offset 3 mm, held mid (10, 10, 448.5) mm: true-tip offset (mm)'][-2:] == ['', '']
    lines = bo.lines_of(rows, [0, 1])
    assert lines[0].split()[:4] == ['figure', 'seed', '0', 'seed']
    md = bo.lines_of(rows, [0, 1], markdown=True)
    assert all(ln.count('|') == md[0].count('|') for ln in md)
    # a missing seed shows as FAIL, not as met
    assert bo.verdict([0.1, None], 1.0) == 'FAIL' and bo.mean_of([0.1, None]) is None


# Pressures (kPa) whose steady state is each held set-point, and the point the true tip must reach under
# the 3 mm bias (found once by least squares on Simulator.static_tip, from random starts).
REACHED_BY = {
    'mid': ([22.373, 7.858, 9.724, 0.746, 29.466, 38.621, 19.178, 27.011, 25.302],
            [24.744, 31.885, 16.876, 21.822, 0.999, 39.704, 3.925, 31.724, 30.726]),
    'bowl': ([9.225, 10.776, 19.817, 6.644, 21.822, 28.276, 25.746, 17.986, 36.403],
             [14.078, 30.282, 30.546, 13.64, 7.613, 33.356, 40.0, 12.537, 19.694]),
}


@pytest.mark.parametrize('name', sorted(REACHED_BY))
def test_the_held_set_points_are_reachable_with_and_without_the_bias(bo, name):
    """Each held set-point, and that point less the bias, is a steady state of the simulator for
    pressures within 0-40 kPa, well inside the lateral reach (not on the workspace's rim)."""
    from chordata_sim import workspace
    from chordata_sim.simulator import Simulator
    from dkmpc_controller.plant_changes import TIP_OFFSET_M
    sim = Simulator()
    p = np.array(bo.SETPOINTS[name])
    assert 0.01 < np.hypot(*p[:2]) < 0.5 * workspace.STATIC_LATERAL_INSCRIBED_M
    for target, u in zip((p, p - np.array(TIP_OFFSET_M)), REACHED_BY[name]):
        assert np.all((np.array(u) >= 0.0) & (np.array(u) <= 40.0))
        np.testing.assert_allclose(sim.static_tip(np.array(u)), target, rtol=0, atol=1e-5)
