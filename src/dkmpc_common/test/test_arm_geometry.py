"""The arm's geometry (dkmpc_common.arm_geometry): the one plausibility box, the millimetre rule and the
bowl, and that the tracker, the reference node and the simulator take them from there."""
import numpy as np
import pytest

from dkmpc_common.arm_geometry import PLAUSIBLE_MAX_M, PLAUSIBLE_MIN_M, PlausibleVolume, bowl_z, read_as_millimetres


def test_the_box_holds_the_arm_and_nothing_a_unit_mistake_makes():
    """(-0.6, -0.6, -0.3) .. (0.6, 0.6, 0.8) m: the hanging and bent arm inside, 1 cm past any face outside."""
    box = PlausibleVolume()
    assert box.contains(np.array([0.0, 0.0, 0.45])) and box.contains(np.array([0.12, 0.0, 0.43]))
    faces = [[0.61, 0, 0.4], [-0.61, 0, 0.4], [0, 0.61, 0.4], [0, -0.61, 0.4], [0, 0, 0.81], [0, 0, -0.31]]
    inner = [[0.59, 0, 0.4], [-0.59, 0, 0.4], [0, 0.59, 0.4], [0, -0.59, 0.4], [0, 0, 0.79], [0, 0, -0.29]]
    assert box.outside(faces).all() and not box.outside(inner).any()
    assert [box.contains(np.array(p)) for p in faces] == [False] * 6
    assert box.describe() == 'plausible.min_m [-0.6, -0.6, -0.3] .. plausible.max_m [0.6, 0.6, 0.8]'
    with pytest.raises(ValueError, match=r'plausible.min_m \[0.0, 0.0, 1.0\] must be below plausible.max_m'):
        PlausibleVolume([0.0, 0.0, 1.0], [1.0, 1.0, 0.5])


def test_millimetres_are_a_far_point_that_is_plausible_divided_by_1000():
    box = PlausibleVolume()
    assert read_as_millimetres([0.0, 0.0, 450.0], box)          # the tip at rest, in mm
    assert read_as_millimetres([20.0, 0.0, 449.0], box)
    assert not read_as_millimetres([0.0, 0.0, 2.3], box)        # a wrong calibration, not a unit
    assert not read_as_millimetres([0.0, 0.0, 9.0], box)        # no further than a tracker sees: not mm
    assert not read_as_millimetres([0.0, 0.0, 5000.0], box)     # 5 m in mm is no tip either
    # a camera point: divided by 1000, then into chordata_base
    assert read_as_millimetres([0.0, 0.0, 1450.0], box, lambda q: q - [0.0, 0.0, 1.0])
    assert not read_as_millimetres([0.0, 0.0, 1450.0], box)


def test_the_bowl_is_450_mm_minus_r2_over_600_mm():
    assert bowl_z(0.0) == pytest.approx(0.45)
    assert bowl_z(0.06) == pytest.approx(0.444)
    np.testing.assert_allclose(bowl_z(np.array([0.03, 0.12])), [0.4485, 0.426])


def test_the_tracker_the_reference_and_the_simulator_use_this_geometry():
    from chordata_driver.settings import TrackerSettings
    from chordata_sim import workspace
    from dkmpc_controller.settings import ReferenceSettings
    from dkmpc_controller.trajectories import on_bowl
    for s in (TrackerSettings(backend='udp'), ReferenceSettings()):
        assert (tuple(s.plausible.min_m), tuple(s.plausible.max_m)) == (PLAUSIBLE_MIN_M, PLAUSIBLE_MAX_M)
    np.testing.assert_allclose(on_bowl([[0.03, 0.04]])[0], [0.03, 0.04, bowl_z(0.05)])
    assert workspace.inside_static(np.array([0.1, 0.0, bowl_z(0.1)]))
    assert not workspace.inside_static(np.array([0.1, 0.0, bowl_z(0.1) + 0.01]))
