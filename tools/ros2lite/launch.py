"""ros2 launch PACKAGE FILE [NAME:=VALUE ...] (or ros2 launch PATH ...): the CLI around launch_file
(reading the file) and launch_run (the processes)."""
import argparse
import os
import shlex
import sys

from . import launch_file
from .launch_run import Supervisor

USAGE = 'ros2 launch [-h] [-s] [-p] PACKAGE_NAME LAUNCH_FILE_NAME [NAME:=VALUE ...] | ros2 launch PATH [NAME:=VALUE ...]'


def find_launch_file(pkg, name):
    """share/PKG/launch/NAME, or NAME anywhere under share/PKG (as ros2 launch searches)."""
    share = launch_file.default_share(pkg)
    direct = os.path.join(share, 'launch', name)
    if os.path.isfile(direct):
        return direct
    for root, _dirs, files in os.walk(share):
        if name in files:
            return os.path.join(root, name)
    found = sorted(f for _r, _d, fs in os.walk(share) for f in fs if '.launch.' in f or f.endswith('_launch.py'))
    raise launch_file.LaunchError(f"file '{name}' was not found in the share directory of package '{pkg}' "
                                  f'({share}; it has: {", ".join(found) or "no launch files"})')


def show_args(path):
    decls = launch_file.declared_args(path)
    print("Arguments (pass arguments as '<name>:=<value>'):\n")
    for a in decls:
        print(f"    '{a.name}':")
        print(f'        {a.description or "no description given"}')
        if a.default is not None:
            print(f"        (default: '{a.default}')")
        print()


def main(argv):
    ap = argparse.ArgumentParser(prog='ros2 launch', usage=USAGE, description=(
        'Run a launch file (ROS 2 YAML launch format; the subset this workspace uses: arg, let, node, '
        'include, group, push-ros-namespace, if/unless, $(var), $(find-pkg-share), $(env), $(dirname), '
        '$(eval)). Ctrl-C stops the processes one at a time, the last started first.'))
    ap.add_argument('-s', '--show-args', '--show-arguments', action='store_true',
                    help='Show arguments that may be given to the launch file')
    ap.add_argument('-p', '--print', '--print-description', action='store_true',
                    help='Print the command of every process instead of starting them')
    ap.add_argument('words', nargs='*', metavar='PACKAGE_NAME LAUNCH_FILE_NAME [NAME:=VALUE ...]')
    args = ap.parse_intermixed_args(argv)
    words = args.words
    try:
        if words and (os.path.isfile(words[0]) or words[0].endswith(('.yaml', '.yml'))):
            path, rest = words[0], words[1:]
        elif len(words) >= 2:
            path, rest = find_launch_file(words[0], words[1]), words[2:]
        else:
            ap.print_usage(sys.stderr)
            print('ros2 launch: error: give a package and a launch file, or the path of a launch file',
                  file=sys.stderr)
            return 2
        if not path.endswith(('.yaml', '.yml')):
            raise launch_file.LaunchError(f'{path}: this workspace runs YAML launch files (*.launch.yaml) only; '
                                          'Python and XML launch files need a full ROS 2 install')
        if args.show_args:
            show_args(path)
            return 0
        launch = launch_file.load(path, launch_file.parse_cli_args(rest))
    except launch_file.LaunchError as e:
        print(f'ros2 launch: error: {e}', file=sys.stderr)
        return 2
    if args.print:
        for p in launch.processes:
            print(f'{p.label}: {shlex.join(p.cmd)}')
        return 0
    if not launch.processes:
        print('ros2 launch: the launch file starts no process', file=sys.stderr)
        return 0
    return Supervisor(launch.processes).run()
