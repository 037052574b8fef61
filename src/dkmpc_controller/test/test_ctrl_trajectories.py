"""Reference trajectories and their interpolation by time."""
import numpy as np
import pytest

from dkmpc_common.arm_geometry import bowl_z
from dkmpc_controller.reference_track import ReferenceTrack
from dkmpc_controller.trajectories import DEFAULTS, NAMES, load_csv, make_trajectory


def test_interpolates_holds_before_and_after():
    tr = ReferenceTrack([1.0, 2.0, 4.0], [[0, 0, 0], [1, 0, 0], [1, 2, 0]])
    np.testing.assert_allclose(tr.sample([0.0, 1.0, 1.5, 3.0, 4.0, 9.0]),
                               [[0, 0, 0], [0, 0, 0], [0.5, 0, 0], [1, 1, 0], [1, 2, 0], [1, 2, 0]])
    np.testing.assert_allclose(tr.horizon(1.0, 0.5, 3), [[0.5, 0, 0], [1, 0, 0], [1, 0.5, 0]])
    assert tr.shifted(10).start == 11.0


def test_one_pose_is_a_set_point():
    tr = ReferenceTrack([5.0], [[0.1, 0.2, 0.3]])
    assert tr.is_set_point
    np.testing.assert_allclose(tr.horizon(0.0, 0.05, 4), np.tile([0.1, 0.2, 0.3], (4, 1)))


def test_bad_tracks_are_rejected():
    with pytest.raises(ValueError, match='must not decrease'):
        ReferenceTrack([0, 2, 1], np.zeros((3, 3)))
    with pytest.raises(ValueError, match='non-finite'):
        ReferenceTrack([0, 1], [[0, 0, np.nan], [0, 0, 0]])
    with pytest.raises(ValueError, match='N >= 1'):
        ReferenceTrack([], np.zeros((0, 3)))


@pytest.mark.parametrize('name', ['O', 'T', 'H', 'U'])
def test_letters_fit_the_square_and_run_at_constant_speed(name):
    t, xyz = make_trajectory(name, size=0.04, centre=(0.01, -0.02, 0.4), duration=20.0, dt=0.05)
    assert t[0] == 0 and t[-1] == pytest.approx(20.0)
    assert np.all(np.abs(xyz[:, 0] - 0.01) <= 0.02 + 1e-12)
    assert np.all(np.abs(xyz[:, 1] + 0.02) <= 0.02 + 1e-12)
    np.testing.assert_allclose(xyz[:, 2], 0.4)               # plane 'xy' keeps z
    v = np.linalg.norm(np.diff(xyz, axis=0), axis=1) / np.diff(t)
    assert v.max() < 1.05 * v.mean() + 1e-6 and v.min() > 0.3 * v.mean()
    assert np.ptp(xyz[:, 0]) == pytest.approx(0.04, rel=0.01)


def test_circle_is_a_closed_circle_and_speed_sets_duration():
    t, xyz = make_trajectory('O', size=0.04, centre=(0, 0, 0.4), speed=0.005, plane='xz')
    r = np.hypot(xyz[:, 0], xyz[:, 2] - 0.4)
    np.testing.assert_allclose(r, 0.02, atol=1e-4)
    np.testing.assert_allclose(xyz[0], xyz[-1], atol=1e-9)
    assert t[-1] == pytest.approx(np.pi * 0.04 / 0.005, rel=0.01)
    np.testing.assert_allclose(xyz[:, 1], 0.0)


def test_targets_are_five_held_corners():
    t, xyz = make_trajectory('targets', size=0.06, centre=(0, 0, 0.4), dwell=5.0)
    tr = ReferenceTrack(t, xyz)
    mids = tr.sample(np.arange(5) * 5.0 + 2.5)
    np.testing.assert_allclose(np.abs(mids[:, :2]), 0.03)
    np.testing.assert_allclose(mids[0], mids[4])
    assert len({tuple(p) for p in mids[:4].round(6)}) == 4
    np.testing.assert_allclose(tr.sample([4.98]), tr.sample([0.0]))   # a step, not a ramp


def test_csv_round_trip_and_errors(tmp_path):
    p = tmp_path / 'path.csv'
    p.write_text('t,x,y,z\n10,0,0,0.4\n11,0.01,0,0.4\n')
    t, xyz = make_trajectory(str(p))
    np.testing.assert_allclose(t, [0, 1])
    np.testing.assert_allclose(xyz[1], [0.01, 0, 0.4])
    bad = tmp_path / 'bad.csv'
    bad.write_text('t,x,y,z\n0,0,0,0\n1,0,oops,0\n')
    with pytest.raises(ValueError, match='bad.csv:3'):
        load_csv(str(bad))
    (tmp_path / 'hdr.csv').write_text('a,b\n1,2\n')
    with pytest.raises(ValueError, match='t,x,y,z'):
        load_csv(str(tmp_path / 'hdr.csv'))
    with pytest.raises(ValueError, match='does not exist'):
        make_trajectory(str(tmp_path / 'none.csv'))


def test_unknown_names_and_options_are_named():
    with pytest.raises(ValueError, match='unknown trajectory'):
        make_trajectory('W')
    with pytest.raises(ValueError, match='plane'):
        make_trajectory('O', plane='ab')
    assert set(NAMES) == {'O', 'T', 'H', 'U', 'targets', 'circle', 'figure8', 'steps'} and DEFAULTS['size'] > 0


@pytest.mark.parametrize('name', ['O', 'T', 'H', 'U', 'targets'])
def test_defaults_lie_inside_the_simulators_static_workspace(name):
    from chordata_sim import workspace
    _, xyz = make_trajectory(name)
    assert np.all(workspace.inside_static(xyz, tol=0.0)), name
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    assert np.all(np.abs(xyz[:, 2] - bowl_z(r)) < 0.002)   # near the bowl's centre surface


def test_a_path_in_millimetres_is_refused_with_a_hint():
    from dkmpc_controller.trajectories import check_plausible
    check_plausible([[0.0, 0.0, 0.4485], [0.02, 0.0, 0.449]])
    with pytest.raises(ValueError, match=r"^line.csv: point 1 at \[20, 0, 449\] m is outside the plausible volume "
                                         r"\[-0.6, -0.6, -0.3\]..\[0.6, 0.6, 0.8\] m \(millimetres read as metres\?\); "
                                         r"1 of 2 points are outside it$"):
        check_plausible([[0.0, 0.0, 0.4485], [20.0, 0.0, 449.0]], name='line.csv')
    with pytest.raises(ValueError, match=r'at \[0, 0, 0.9\] m is outside the plausible volume .* m; 1 of 1 points are outside it$'):
        check_plausible([[0.0, 0.0, 0.9]])


def test_excursion_outside_a_range():
    from dkmpc_controller.trajectories import excursion
    out = excursion([[0.0, 0.0, 0.44], [0.12, -0.01, 0.46]], [-0.1, -0.1, 0.42], [0.1, 0.1, 0.45])
    np.testing.assert_allclose(out, [0.02, 0.0, 0.01], atol=1e-12)
    np.testing.assert_allclose(excursion([[0.0, 0.0]], [-1, -1], [1, 1]), [0.0, 0.0])


@pytest.mark.parametrize('name, width, height', [('circle', 0.07, 0.07), ('figure8', 0.07, 0.035)])
def test_fast_figures_lie_on_the_bowl_at_constant_speed(name, width, height):
    t, xyz = make_trajectory(name, speed=0.1)
    np.testing.assert_allclose(np.ptp(xyz[:, 0]), width, rtol=1e-3)
    np.testing.assert_allclose(np.ptp(xyz[:, 1]), height, rtol=2e-2)
    r2 = np.sum(xyz[:, :2] ** 2, axis=1)
    np.testing.assert_allclose(xyz[:, 2], 0.450 - r2 / 0.6, atol=1e-6)            # on the bowl (chords: < 1 um)
    v = np.linalg.norm(np.diff(xyz, axis=0), axis=1) / np.diff(t)
    np.testing.assert_allclose(v[1:-1], 0.1, rtol=0.02)


def test_steps_are_held_corners_of_a_square_on_the_bowl():
    t, xyz = make_trajectory('steps', size=0.06, dwell=2.0)
    corners = xyz[::2]
    assert len(corners) == 5 and np.allclose(corners[0], corners[-1])
    np.testing.assert_allclose(np.abs(corners[:, :2]), 0.03)
    np.testing.assert_allclose(np.linalg.norm(np.diff(corners, axis=0), axis=1), 0.06, rtol=1e-3)
    np.testing.assert_allclose(t[::2], [0, 2, 4, 6, 8])
