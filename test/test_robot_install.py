"""The robot PC's install (`./dkmpc setup --robot`, requirements-robot.txt): its executables start
without torch, scipy or the QP solvers, and its list pins the ROS wheels as requirements.txt does."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# what the robot install holds (docs/usage.md "A robot PC"): the drivers, the simulator and the recorder
ROBOT_EXECUTABLES = {
    'tracker': 'chordata_driver.tracker_node', 'valves': 'chordata_driver.valves_node',
    'calibrate': 'chordata_driver.calibrate_node', 'check': 'chordata_driver.check_node',
    'sim': 'chordata_sim.sim_node',
    'record': 'dkmpc_model.record_cli', 'play': 'dkmpc_model.play_cli', 'excite': 'dkmpc_model.excite_node',
}
NOT_THERE = ('torch', 'scipy', 'daqp', 'osqp', 'numba', 'elastica', 'matplotlib', 'foxglove')

BLOCKER = f'''
import sys
class NotInstalled:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {NOT_THERE!r}:
            raise ModuleNotFoundError(f'No module named {{name!r}} (not in the robot install)')
sys.meta_path.insert(0, NotInstalled())
'''


def requirements(name):
    lines = (ROOT / name).read_text().splitlines()
    return {re.split(r'[=<>\[ ]', ln)[0].lower(): ln for ln in (ln.strip() for ln in lines)
            if ln and not ln.startswith('#')}


@pytest.mark.parametrize('exe', sorted(ROBOT_EXECUTABLES))
def test_the_robot_executables_import_and_answer_help_without_torch(exe):
    module = ROBOT_EXECUTABLES[exe]
    code = BLOCKER + f'''
import importlib
mod = importlib.import_module({module!r})
try:
    rc = mod.main([{exe!r}, '--help'])
except SystemExit as e:          # the argparse tools exit from --help
    rc = e.code
assert rc in (0, None), rc
print('loaded:', sorted(m for m in {NOT_THERE!r} if m in sys.modules))
'''
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert 'loaded: []' in r.stdout and 'usage' in r.stdout.lower()


def test_the_blocker_would_catch_an_import_of_torch():
    code = BLOCKER + 'import dkmpc_model.training.deep\n'
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "No module named 'torch' (not in the robot install)" in r.stderr


def test_the_robot_requirements_pin_the_ros_wheels_as_the_workspace_and_hold_no_torch():
    full, robot = requirements('requirements.txt'), requirements('requirements-robot.txt')
    ros = {k for k in full if k.startswith('ros-jazzy-')}
    assert ros == {k for k in robot if k.startswith('ros-jazzy-')}
    assert all(robot[k] == full[k] for k in ros), {k: (robot[k], full[k]) for k in ros if robot[k] != full[k]}
    assert not set(robot) & {'torch', 'scipy', 'daqp', 'osqp', 'pyelastica', 'numba', 'matplotlib', 'foxglove-sdk'}
    assert robot['setuptools'] == full['setuptools']          # colcon-core's bound
