"""ros2 interface show TYPE: the definition file, with every nested type expanded under its field (a tab
per level), as ros2cli prints it.  Read from share/PKG/{msg,srv}/NAME.{msg,srv} of the ament index."""
import argparse
import os
import re

from . import graph

PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
              'uint32', 'int64', 'uint64', 'string', 'wstring'}


def definition_path(type_name):
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], None, parts[1]]
    if len(parts) != 3:
        graph.fail(f"Invalid type '{type_name}' (give PACKAGE/msg/NAME or PACKAGE/srv/NAME)", 2)
    pkg, kind, name = parts
    try:
        share = get_package_share_directory(pkg)
    except (PackageNotFoundError, ValueError):
        graph.fail(f"Unknown package '{pkg}'")
    for k in ([kind] if kind else ['msg', 'srv', 'action']):
        path = os.path.join(share, k, f'{name}.{k}')
        if os.path.isfile(path):
            return path, pkg
    graph.fail(f"Could not find the interface '{type_name}'")


def nested_type(field_type, pkg):
    base = re.sub(r'\[.*\]$', '', field_type.split('<=')[0])
    if base in PRIMITIVES:
        return None
    if base == 'Header':
        return 'std_msgs/msg/Header'
    if '/' in base:
        p, n = base.split('/', 1)
        return f'{p}/msg/{n}' if '/' not in n else base
    return f'{pkg}/msg/{base}'


def expand(lines, pkg, depth, comments):
    out = []
    for line in lines:
        stripped = line.strip()
        if not comments and (not stripped or stripped.startswith('#')):
            continue
        if depth and (not stripped or stripped.startswith('#')):
            continue                               # nested definitions without their comments
        out.append('\t' * depth + line.rstrip())
        words = stripped.split()
        if len(words) >= 2 and not stripped.startswith('#') and '=' not in words[1]:
            nested = nested_type(words[0], pkg)
            if nested:
                path, npkg = definition_path(nested)
                with open(path) as f:
                    out += expand(f.read().splitlines(), npkg, depth + 1, comments)
    return out


def cmd_show(argv):
    ap = argparse.ArgumentParser(prog='ros2 interface show', description='Output the interface definition')
    ap.add_argument('type', help="Show an interface definition (e.g. 'example_interfaces/msg/String')")
    ap.add_argument('--no-comments', action='store_true', help='Show the definition without comments')
    args = ap.parse_args(argv)
    path, pkg = definition_path(args.type)
    with open(path) as f:
        print('\n'.join(expand(f.read().splitlines(), pkg, 0, not args.no_comments)))


VERBS = {'show': cmd_show}      # tools/bin/ros2 dispatches `ros2 interface show ...`
