"""What each layer may import: the cores no rclpy, nor the rclpy glue dkmpc_ros (every module of dkmpc_common and
of dkmpc_model's subpackages data, models and training is a core; dkmpc_model's executables are its top-level
modules); the model and controller no simulator (only the in-process runners, data.collect_sim and
closed_loop_in_process, drive it); the driver neither the simulator nor the model; no production module the
test doubles (the testing subpackages)."""
import pkgutil
import subprocess
import sys

import pytest

CHECK = '''
import importlib, sys
for name in {blocked!r}:
    sys.modules[name] = None                  # an import of it fails
failed = []
for mod in {modules!r}:
    try:
        importlib.import_module(mod)
    except ImportError as e:
        failed.append(f'{{mod}}: {{e}}')
print('\\n'.join(failed))
sys.exit(1 if failed else 0)
'''



def modules_of(package, subpackages=('',)):
    """Every module of the package (or of its subpackages), found on disk: a module added there is
    checked at once."""
    import importlib
    found = []
    for sub in subpackages:
        pkg = importlib.import_module(f'{package}.{sub}' if sub else package)
        found += [f'{pkg.__name__}.{m.name}' for m in pkgutil.iter_modules(pkg.__path__) if not m.ispkg]
    return found


MODEL_CORES = modules_of('dkmpc_model', ('data', 'models', 'training'))
COMMON = modules_of('dkmpc_common')
assert len(MODEL_CORES) > 20 and len(COMMON) >= 6, (MODEL_CORES, COMMON)   # the layout is found, not []
# the rclpy-free cores: none of them imports rclpy, nor the rclpy glue (dkmpc_ros) on top of it
CORES = ['chordata_sim.config', 'chordata_sim.simulator', 'chordata_driver.valve_core', 'chordata_driver.valve_modbus',
         'chordata_driver.serial_protocol', 'chordata_driver.tracker_core', 'chordata_driver.settings',
         'chordata_driver.arm_protocol', 'chordata_driver.calibration', 'chordata_driver.bringup_check',
         *MODEL_CORES, 'dkmpc_controller.mpc', 'dkmpc_controller.estimator', 'dkmpc_controller.targets',
         'dkmpc_controller.control_loop', 'dkmpc_controller.settings', 'dkmpc_controller.status', *COMMON,
         'chordata_driver.testing.fake_valve_mcu', 'chordata_driver.testing.host_firmware',
         'dkmpc_controller.testing.fake_model']
LAYERS = {
    'cores without rclpy': (['rclpy'], [*CORES, 'dkmpc_ros.processes']),
    'cores without the rclpy glue': (['dkmpc_ros'], CORES),
    'model and controller without the simulator': (
        ['chordata_sim'], [*MODEL_CORES, 'dkmpc_model.train_cli', 'dkmpc_model.score_cli',
                           'dkmpc_model.encoder_node', 'dkmpc_model.collect_sim_cli', 'dkmpc_controller.mpc',
                           'dkmpc_controller.evaluate_cli', 'dkmpc_controller.plant_changes', 'dkmpc_controller.mpc_node',
                           'dkmpc_controller.closed_loop_over_dds', 'dkmpc_controller.closed_loop_in_process']),
    'driver without the simulator or the model': (
        ['chordata_sim', 'dkmpc_model', 'dkmpc_controller'],
        ['chordata_driver.tracker_node', 'chordata_driver.valves_node', 'chordata_driver.settings',
         'chordata_driver.calibrate_node', 'chordata_driver.check_node', 'chordata_driver.ros_arm']),
    'simulator without the model or the controller': (
        ['dkmpc_model', 'dkmpc_controller', 'chordata_driver'], ['chordata_sim.sim_node', 'chordata_sim.simulator']),
    'production without the test doubles': (
        ['chordata_driver.testing', 'dkmpc_controller.testing'],
        ['chordata_driver.tracker_node', 'chordata_driver.valves_node', 'chordata_driver.calibrate_node',
         'chordata_driver.check_node', 'chordata_driver.ros_arm', 'dkmpc_controller.mpc_node',
         'dkmpc_controller.reference_node', 'dkmpc_controller.evaluate_cli', 'dkmpc_controller.viz_node',
         'dkmpc_controller.closed_loop_over_dds', 'dkmpc_controller.closed_loop_in_process', 'dkmpc_model.train_cli',
         'dkmpc_model.encoder_node', 'chordata_sim.sim_node']),
}


@pytest.mark.slow
@pytest.mark.parametrize('layer', sorted(LAYERS))
def test_layer_imports(layer):
    blocked, modules = LAYERS[layer]
    r = subprocess.run([sys.executable, '-c', CHECK.format(blocked=blocked, modules=modules)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
