"""The one `main()` of every dkmpc node (Jazzy style).

    def main(args=None):
        return run_node('ros2 run dkmpc_controller mpc', MPCNode, [MPCSettings], __doc__, args)

- ``-h`` / ``--help`` prints the node's description and every parameter (type, default, range,
  meaning) and exits 0 before rclpy starts: no node, no publisher, no device is touched.
- Any other argument outside ``--ros-args`` is refused (``mpc model:=x`` forgot ``--ros-args -p``).
- A parameter file that is not there (``--params-file FILE``) is one line naming it and exit code 2
  (rcl would raise a parse error of the whole command line).
- A node that cannot be built (a bad or unknown parameter, a model file that does not load, a
  device that does not open) ends with one line and exit code 2.
- Ctrl-C, SIGTERM and external shutdown end it quietly (exit 0), also when the shutdown catches a
  callback mid-publish; an error while it runs keeps its traceback.
- A node may define ``run()`` (its own spin loop; an int it returns is the exit code) and
  ``on_exit()`` (venting, final commands, reader threads), called in that order before it is
  destroyed.
- Run as its process's entry point (``args`` None: the console script calls ``main()``), the node
  ends the process once it is destroyed and rclpy is shut down, without the interpreter's teardown
  (``exit_process``); called with arguments (tests, tools) it returns the exit code.
"""
import os
import sys
import threading

from dkmpc_common.settings import SettingsError
from dkmpc_common.settings_help import help_lines


def help_text(prog, description, settings):
    lines = [f'usage: {prog} [-h] [--ros-args -p NAME:=VALUE ... --params-file FILE.yaml ...]', '',
             (description or '').strip(), '', 'parameters:']
    for cls in settings:
        lines += ['  ' + line for line in help_lines(cls)]
    return '\n'.join(lines)


def missing_params_files(argv):
    """The --params-file arguments of argv (within --ros-args) that name no readable file."""
    missing, in_ros = [], False
    for i, a in enumerate(argv):
        if a == '--ros-args':
            in_ros = True
        elif a == '--':
            in_ros = False
        elif in_ros and a == '--params-file' and i + 1 < len(argv):
            path = argv[i + 1]
            if not (os.path.isfile(path) and os.access(path, os.R_OK)):
                missing.append(path)
    return missing


def exit_process(code):
    """sys.exit(code) without the interpreter's teardown, when only the main thread is left (else a
    plain sys.exit, which waits for the others).  What that teardown does after a node's clean end is
    Fast DDS's static teardown, with a fixed 0.1 s sleep in it: 0.17 s of every process's stop, which
    a launch or a test pays once per node."""
    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        sys.exit(code)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def run_node(prog, factory, settings, description, args=None, signal_handler_options=None):
    rc = _run_node(prog, factory, settings, description, args, signal_handler_options)
    if args is None:
        exit_process(rc)
    return rc


def _run_node(prog, factory, settings, description, args, signal_handler_options):
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import remove_ros_args

    name = prog.split()[-1]
    argv = list(sys.argv if args is None else args)
    for path in missing_params_files(argv):
        where = '' if os.path.isabs(path) else f' (relative to {os.getcwd()})'
        print(f'{name}: parameter file {path} not found{where}', file=sys.stderr)
        return 2
    try:
        rest = remove_ros_args(argv)[1:]
    except Exception as e:  # noqa: BLE001 - rcl's parse error of a malformed --ros-args: one line
        print(f'{name}: bad --ros-args: {str(e).splitlines()[0]}', file=sys.stderr)
        return 2
    if '-h' in rest or '--help' in rest:
        print(help_text(prog, description, settings))
        return 0
    if rest:
        print(f'{name}: unexpected argument(s) {" ".join(rest)}: node parameters go after --ros-args, '
              f'e.g. {prog} --ros-args -p NAME:=VALUE (--help lists them)', file=sys.stderr)
        return 2
    try:
        if signal_handler_options is None:
            rclpy.init(args=argv)
        else:
            rclpy.init(args=argv, signal_handler_options=signal_handler_options)
    except Exception as e:  # noqa: BLE001 - malformed --ros-args: one line
        print(f'{name}: bad --ros-args: {e}', file=sys.stderr)
        return 2
    node = None
    try:
        try:
            node = factory()
        except (KeyboardInterrupt, ExternalShutdownException):
            raise
        except SettingsError as e:
            print(str(e), file=sys.stderr)
            return 2
        except Exception as e:  # noqa: BLE001 - a configuration error: one line, not a traceback
            print(f'{name}: {type(e).__name__}: {e}', file=sys.stderr)
            return 2
        run = getattr(node, 'run', None)
        try:
            rc = run() if run is not None else rclpy.spin(node)
            if isinstance(rc, int):   # a tool's run() returns its exit code (check: a channel flagged)
                return rc
        except Exception:
            if node.context.ok():
                raise
            # SIGTERM shut the context down under a callback in flight (its publish then fails):
            # a clean end, not an error
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            on_exit = getattr(node, 'on_exit', None)
            if on_exit is not None:
                on_exit()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
