"""Every node's command line: --help lists its parameters and touches nothing; a typo or a wrong type
is one line naming the parameter (and the closest known name) and exit 2."""
import pytest

import dkmpc_testing
from chordata_driver.calibrate_node import CalibrateSettings
from chordata_driver.check_node import CheckSettings
from chordata_driver.settings import TrackerSettings, ValveSettings
from chordata_sim.config import SimConfig
from chordata_sim.sim_node import SimNodeSettings
from dkmpc_common import topics
from dkmpc_common.settings import names
from dkmpc_controller.settings import MPCNodeSettings, ReferenceSettings, VizSettings
from dkmpc_model.data.excitation import ExciteSettings
from dkmpc_model.encoder_node import EncoderSettings

NODES = {
    ('chordata_sim', 'sim'): [SimNodeSettings, SimConfig],
    ('chordata_driver', 'tracker'): [TrackerSettings],
    ('chordata_driver', 'valves'): [ValveSettings],
    ('chordata_driver', 'calibrate'): [CalibrateSettings],
    ('chordata_driver', 'check'): [CheckSettings],
    ('dkmpc_model', 'excite'): [ExciteSettings],
    ('dkmpc_model', 'encoder'): [EncoderSettings],
    ('dkmpc_controller', 'mpc'): [MPCNodeSettings],
    ('dkmpc_controller', 'reference'): [ReferenceSettings],
    ('dkmpc_controller', 'viz'): [VizSettings],
}


@pytest.mark.parametrize('pkg, exe', sorted(NODES))
def test_help_lists_every_parameter_and_exits_0(launch, pkg, exe):
    proc = launch(pkg, exe, '--help')
    assert proc.wait(timeout=30) == 0, proc.output()
    out = proc.output()
    assert out.startswith(f'usage: ros2 run {pkg} {exe}'), out
    # written for users: no developer notes (issue 27 saw "ROS glue ...", "MPCNodeSettings (settings.py)")
    assert not any(w in out for w in ('ROS glue', 'glue only', 'settings.py', 'Settings (')), out[:600]
    for cls in NODES[(pkg, exe)]:
        for name in names(cls):
            assert f'\n  {name} (' in out, (name, out)


@pytest.mark.graph
def test_excite_help_sends_nothing(ros_node, launch):
    from dkmpc_msgs.msg import PressureCommand
    from dkmpc_ros import qos
    got = []
    ros_node.create_subscription(PressureCommand, topics.resolved(topics.PRESSURE_CMD), got.append, qos.STREAM_IN)
    proc = launch('dkmpc_model', 'excite', '--help', '--ros-args', '-p', 'wait_for_subscriber_s:=0.0')
    assert proc.wait(timeout=30) == 0
    dkmpc_testing.spin_for(ros_node, 1.0)
    assert got == [] and 'exciting' not in proc.output()


@pytest.mark.parametrize('pkg, exe, arg, words', [
    ('dkmpc_controller', 'mpc', 'horizn:=20', "unknown parameter 'horizn' (did you mean horizon?)"),
    ('chordata_driver', 'valves', 'limit.max_kpa:=[20.0]', "unknown parameter 'limit.max_kpa' (did you mean "
                                                           'limits.max_kpa?)'),
    ('chordata_driver', 'valves', 'watchdog_timeout:=0.1', "'watchdog_timeout' (did you mean watchdog_timeout_s?)"),
    ('dkmpc_model', 'excite', 'duration:=20', "unknown parameter 'duration' (did you mean duration_s?)"),
    # the names that differed between nodes (issue 27): the old one is refused naming the new
    ('dkmpc_controller', 'reference', 'duration:=20', "unknown parameter 'duration' (renamed: it is duration_s now)"),
    ('dkmpc_controller', 'reference', 'plausible_min_m:=[0.0,0.0,0.0]',
     "unknown parameter 'plausible_min_m' (renamed: it is plausible.min_m now)"),
    # a range error in the settings' words, not rclpy's "Parameter horizon out of range. Min: 1, ..."
    ('dkmpc_controller', 'mpc', 'horizon:=500', 'mpc: horizon = 500 is outside [1, 200] steps'),
    ('dkmpc_controller', 'reference', 'size:=5.0', 'reference: size = 5.0 is outside [0.0, 1.0] m'),
    ('chordata_sim', 'sim', 'arm.payload:=0.1', "unknown parameter 'arm.payload' (did you mean arm.payload_kg?)"),
    ('dkmpc_controller', 'reference', 'trajectry:=T', "(did you mean trajectory?)"),
    ('dkmpc_controller', 'viz', 'prt:=9000', "unknown parameter 'prt' (did you mean port?)"),
    ('chordata_driver', 'tracker', 'backend:=udp', 'calibration.translation_m is required'),
    ('dkmpc_model', 'encoder', 'max_batch:=many', 'max_batch must be an integer'),
    ('chordata_driver', 'valves', 'limits.max_kpa:=abc', 'limits.max_kpa must be a list'),
    ('chordata_driver', 'valves', 'limits.max_kpa:=[400.0]', 'limits.max_kpa [400.0] is above rated_max_kpa = 40 kPa'),
])
def test_a_mistyped_parameter_is_one_line_and_exit_2(launch, pkg, exe, arg, words):
    extra = ['-p', 'backend:=null'] if exe == 'valves' else []
    proc = launch(pkg, exe, '--ros-args', '-p', arg, *extra)
    assert proc.wait(timeout=30) == 2, proc.output()
    out = dkmpc_testing.without_dds_log(proc.output())
    assert words in out and 'Traceback' not in out, out
    assert len([line for line in out.splitlines() if line.strip()]) == 1, out


@pytest.mark.parametrize('pkg, exe', [('dkmpc_controller', 'reference'), ('chordata_driver', 'valves')])
def test_a_params_file_that_is_not_there_is_one_line_and_exit_2(launch, pkg, exe):
    out = one_line_exit_2(launch(pkg, exe, '--ros-args', '--params-file', '/no/such/file.yaml'))
    assert out.strip() == f'{exe}: parameter file /no/such/file.yaml not found', out


def test_reference_help_lists_every_trajectory(launch):
    proc = launch('dkmpc_controller', 'reference', '--help')
    assert proc.wait(timeout=30) == 0
    line = next(ln for ln in proc.output().splitlines() if ln.strip().startswith('trajectory ('))
    from dkmpc_controller.trajectories import NAMES
    for name in NAMES:
        assert f' {name} ' in line.replace(',', ' ').replace('|', ' ').replace('(', ' '), (name, line)


def one_line_exit_2(proc):
    assert proc.wait(timeout=30) == 2, proc.output()
    out = dkmpc_testing.without_dds_log(proc.output())
    assert 'Traceback' not in out and len([line for line in out.splitlines() if line.strip()]) == 1, out
    return out


def test_the_tracker_names_every_missing_parameter_in_one_line(launch):
    out = one_line_exit_2(launch('chordata_driver', 'tracker', '--ros-args', '-p', 'backend:=mtc'))
    for name in ('calibration.translation_m', 'calibration.rotation_xyzw', 'mtc.library', 'mtc.calibration_dir',
                 'mtc.marker_dir', 'mtc.marker_name'):
        assert f'{name} is required (backend mtc)' in out, (name, out)


@pytest.mark.parametrize('model, words', [
    (None, 'mpc: model is required'),
    ('missing.npz', 'missing.npz is missing (no such file)'),
    ('damaged.npz', 'damaged.npz is truncated or corrupt'),
])
def test_the_mpc_without_a_loadable_model_is_one_line_and_exit_2(launch, tmp_path, model, words):
    (tmp_path / 'damaged.npz').write_bytes(b'PK\x03\x04 not really a zip archive' * 10)
    args = [] if model is None else ['-p', f'model:={tmp_path / model}']
    out = one_line_exit_2(launch('dkmpc_controller', 'mpc', '--ros-args', *args))
    assert words in out, out
