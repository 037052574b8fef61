"""The `main()` of a plain node (Jazzy style), shared by the dkmpc nodes.

A node that cannot be built (a missing or bad parameter, a model file that does not load) ends
with one clear line and exit code 2; Ctrl-C and external shutdown end it quietly; an error
while it runs keeps its traceback.
"""
import sys

import rclpy
from rclpy.executors import ExternalShutdownException


def run_node(name, factory, args=None):
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = factory()
        except (KeyboardInterrupt, ExternalShutdownException):
            raise
        except Exception as e:  # noqa: BLE001 - a configuration error: one line, not a traceback
            print(f'{name}: {type(e).__name__}: {e}', file=sys.stderr)
            return 2
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
