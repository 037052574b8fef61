"""./dkmpc demo: the main job on the simulator.

The full pipeline (collect the paper's dataset, train DK-MPC and K-MPC, run the experiments,
a live run over DDS) is assembled here as the packages that provide each stage land.  Until a
stage's executables exist, it is listed as missing, never faked.
"""
import sys

from ament_index_python.packages import PackageNotFoundError, get_package_prefix
import os

STAGES = [
    ('collect the training data in-process', 'dkmpc_model', 'collect_sim'),
    ('train DK-MPC and K-MPC', 'dkmpc_model', 'train'),
    ('run the trajectory experiments (Table I)', 'dkmpc_controller', 'evaluate'),
    ('live run over DDS (sim, reference, mpc)', 'chordata_sim', 'sim'),
]


def available(pkg, exe):
    try:
        return os.access(os.path.join(get_package_prefix(pkg), 'lib', pkg, exe), os.X_OK)
    except PackageNotFoundError:
        return False


def main():
    missing = [(what, pkg, exe) for what, pkg, exe in STAGES if not available(pkg, exe)]
    for what, pkg, exe in STAGES:
        print(f"  [{'ready' if (what, pkg, exe) not in missing else 'missing'}] {what} ({pkg} {exe})")
    if missing:
        print('demo: not every stage is built yet; nothing was run.', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
