"""ros2 bag info BAG, with rosbag2's output (read from the bag's metadata.yaml, as rosbag2 does)."""
import argparse
import os
import sys
import time
from pathlib import Path

from . import graph

INDENT = ' ' * 19          # rosbag2 aligns every value after 'Topic information: '


def size(n):
    """rosbag2's format_file_size: 1024-based units, no decimals for bytes, one otherwise."""
    units = ['B', 'KiB', 'MiB', 'GiB', 'TiB']
    i, v = 0, float(n)
    while v >= 1024 and i < 4:
        v, i = v / 1024, i + 1
    return f'{v:.0f} {units[i]}' if i == 0 else f'{v:.1f} {units[i]}'


def time_point(ns):
    """'Dec 15 2026 00:49:12.123456789 (1765759752.123456789)', local time, as rosbag2 prints it."""
    sec, nsec = divmod(int(ns), 1_000_000_000)
    lt = time.localtime(sec)
    return f'{time.strftime("%b", lt)} {lt.tm_mday:2d} {lt.tm_year} {time.strftime("%H:%M:%S", lt)}.{nsec:09d} ' \
           f'({sec}.{nsec:09d})'


def load_metadata(path):
    import yaml
    path = Path(path)
    meta = path / 'metadata.yaml' if path.is_dir() else path
    if path.is_file() and path.name != 'metadata.yaml':
        meta = path.parent / 'metadata.yaml'
    if not meta.exists():
        graph.fail(f"[ERROR] [ros2bag]: No storage could be initialized from the inputs: {path} "
                   '(no bag folder with a metadata.yaml there)')
    try:
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
        info['topics_with_message_count'], info['duration']['nanoseconds']
    except Exception as err:  # noqa: BLE001 - any malformed metadata: one line
        graph.fail(f'[ERROR] [ros2bag]: {meta} is not rosbag2 metadata ({type(err).__name__}: {err})')
    return meta.parent, info


def format_info(folder, info):
    files = info.get('relative_file_paths') or [f['path'] for f in info.get('files', [])]
    total = sum(os.path.getsize(folder / f) for f in files if (folder / f).exists())
    start = int(info['starting_time']['nanoseconds_since_epoch'])
    dur = int(info['duration']['nanoseconds'])
    lines = ['', 'Files:             ' + (f'\n{INDENT}'.join(files) if files else '')]
    lines += [f'Bag size:          {size(total)}',
              f'Storage id:        {info.get("storage_identifier", "")}',
              f'ROS Distro:        {info.get("ros_distro", "")}',
              f'Duration:          {dur // 10**9}.{dur % 10**9:09d}s',
              f'Start:             {time_point(start)}',
              f'End:               {time_point(start + dur)}',
              f'Messages:          {info.get("message_count", 0)}']
    topics = [f'Topic: {t["topic_metadata"]["name"]} | Type: {t["topic_metadata"]["type"]} | '
              f'Count: {t["message_count"]} | Serialization Format: '
              f'{t["topic_metadata"].get("serialization_format", "cdr")}'
              for t in info['topics_with_message_count']]
    lines.append('Topic information: ' + f'\n{INDENT}'.join(topics))
    lines += ['Service:           0', 'Service information: ']
    return '\n'.join(lines)


def cmd_info(argv):
    ap = argparse.ArgumentParser(prog='ros2 bag info', description='Print information about a bag to the screen')
    ap.add_argument('bag_path', help='Bag to open')
    args = ap.parse_args(argv)
    print(format_info(*load_metadata(args.bag_path)))
    sys.stdout.flush()


VERBS = {'info': cmd_info}      # tools/bin/ros2 dispatches `ros2 bag info ...`
