"""The subset of ROS 2's YAML launch format that the workspace's launch files use, read into commands.

No rclpy and no processes here: ``load(path, cli_args)`` reads a ``*.launch.yaml`` (the format of
ros2/launch's launch_yaml and launch_ros's frontend, so the same file runs with ``ros2 launch`` on a
full Jazzy install) and returns the processes it would start, each the command line launch_ros builds
for a node (``EXE [args] --ros-args -r __node:=NAME -r __ns:=NS --params-file F -p N:=V -r A:=B``).
launch_run.py starts and supervises them.

Supported: the actions ``arg`` (name, default, description), ``let``, ``node`` (pkg, exec, name,
namespace, param (name/value, nested name/param groups, from), remap, args, ros_args, respawn,
respawn_delay, on_exit: shutdown, output), ``include`` (file, arg), ``group`` (a list, or scoped /
children), ``push-ros-namespace`` / ``push_ros_namespace``; ``if`` / ``unless`` on any action; the
substitutions ``$(var N)``, ``$(find-pkg-share P)``, ``$(env N [DEFAULT])``, ``$(dirname)``,
``$(eval EXPR)``.  Anything else is refused by name (LaunchError), never ignored.
"""
import ast
import json
import math
import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import yaml


class LaunchError(Exception):
    """A launch file that cannot be run as written (one line: the file, what, and how to fix it)."""


@dataclass
class ArgDecl:
    name: str
    default: object = None          # None: required
    description: str = ''


@dataclass
class ProcessSpec:
    label: str                       # 'mpc-4', as ros2 launch names its processes
    cmd: list
    node_name: str = ''              # fully qualified, when the file names the node
    respawn: bool = False
    respawn_delay: float = 0.0
    shutdown_on_exit: bool = False   # on_exit: shutdown


@dataclass
class Launch:
    processes: list = field(default_factory=list)
    args: list = field(default_factory=list)      # every ArgDecl met, in order (includes too)


ACTIONS = ('arg', 'let', 'node', 'include', 'group', 'push-ros-namespace', 'push_ros_namespace')
NODE_KEYS = {'pkg', 'exec', 'name', 'namespace', 'param', 'remap', 'args', 'ros_args', 'respawn',
             'respawn_delay', 'on_exit', 'output', 'if', 'unless', 'emulate_tty'}


def default_executable(pkg, exe):
    """lib/PKG/EXE under the package's ament prefix (what ros2 run and launch_ros run)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        path = os.path.join(get_package_prefix(pkg), 'lib', pkg, exe)
    except (PackageNotFoundError, ValueError):
        raise LaunchError(f"package '{pkg}' not found (is the workspace built and "
                          'eval "$(./dkmpc env)" run in this shell?)') from None
    if not os.access(path, os.X_OK):
        raise LaunchError(f"package '{pkg}' has no executable '{exe}'")
    return path


def default_share(pkg):
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    try:
        return get_package_share_directory(pkg)
    except (PackageNotFoundError, ValueError):
        raise LaunchError(f"$(find-pkg-share {pkg}): package '{pkg}' not found") from None


class _Context:
    """Launch configurations and the pushed ROS namespace; a group or include works on a copy."""

    def __init__(self, configs, namespace, file):
        self.configs, self.namespace, self.file = configs, namespace, file

    def child(self, file=None):
        return _Context(dict(self.configs), self.namespace, file or self.file)


class _Loader:
    def __init__(self, cli_args, executable, share, environ):
        self.cli_args = dict(cli_args)
        self.executable, self.share = executable, share
        self.environ = os.environ if environ is None else environ
        self.result = Launch()
        self.count = 0

    # substitutions ----------------------------------------------------------------------------
    def subst(self, text, ctx):
        if not isinstance(text, str):
            return text
        out, _ = self._parse(text, 0, ctx, stop=None)
        return out

    def _parse(self, s, i, ctx, stop):
        """Text up to `stop` (a closing character or None) with every $(...) performed."""
        out = []
        while i < len(s):
            if s.startswith('$(', i):
                value, i = self._substitution(s, i + 2, ctx)
                out.append(value)
            elif stop is not None and s[i] in stop:
                break
            else:
                out.append(s[i])
                i += 1
        return ''.join(out), i

    def _substitution(self, s, i, ctx):
        words = []
        while True:
            while i < len(s) and s[i] == ' ':
                i += 1
            if i >= len(s):
                raise LaunchError(f"{ctx.file}: unterminated substitution in '{s}'")
            if s[i] == ')':
                i += 1
                break
            if s[i] in '\'"':
                word, i = self._parse(s, i + 1, ctx, stop=s[i])
                i += 1                                        # the closing quote
            else:
                word, i = self._parse(s, i, ctx, stop=' )')
            words.append(word)
        if not words:
            raise LaunchError(f"{ctx.file}: empty substitution in '{s}'")
        return self._perform(words[0], words[1:], ctx, s), i

    def _perform(self, kind, args, ctx, s):
        if kind == 'var' and len(args) == 1:
            if args[0] not in ctx.configs:
                raise LaunchError(f"{ctx.file}: launch configuration '{args[0]}' does not exist")
            return ctx.configs[args[0]]
        if kind == 'find-pkg-share' and len(args) == 1:
            return self.share(args[0])
        if kind == 'env' and len(args) in (1, 2):
            if args[0] in self.environ:
                return self.environ[args[0]]
            if len(args) == 2:
                return args[1]
            raise LaunchError(f"{ctx.file}: environment variable '{args[0]}' does not exist")
        if kind == 'dirname' and not args:
            return str(Path(ctx.file).resolve().parent)
        if kind == 'eval' and len(args) == 1:
            return _safe_eval(args[0], ctx.file)
        raise LaunchError(f"{ctx.file}: unsupported substitution '$({' '.join([kind, *args])})' in '{s}' "
                          '(this workspace supports var, find-pkg-share, env, dirname, eval)')

    # actions ----------------------------------------------------------------------------------
    def run_file(self, path, ctx):
        path = Path(path)
        if not path.is_file():
            raise LaunchError(f'launch file {path} not found')
        try:
            doc = yaml.safe_load(path.read_text())
        except yaml.YAMLError as e:
            raise LaunchError(f'{path}: not YAML ({str(e).splitlines()[0]})') from None
        if not isinstance(doc, dict) or not isinstance(doc.get('launch'), list):
            raise LaunchError(f"{path}: a YAML launch file is a mapping with a 'launch:' list of actions")
        self.actions(doc['launch'], ctx)

    def actions(self, items, ctx):
        for item in items:
            if not isinstance(item, dict) or len(item) != 1:
                raise LaunchError(f'{ctx.file}: each entry of a launch list is one action '
                                  f'({", ".join(ACTIONS)}), not {item!r}')
            (kind, body), = item.items()
            if kind not in ACTIONS:
                raise LaunchError(f"{ctx.file}: unsupported action '{kind}' "
                                  f'(this workspace runs {", ".join(ACTIONS)})')
            if isinstance(body, dict) and not self._condition(body, ctx, kind):
                continue
            getattr(self, 'do_' + kind.replace('-', '_'))(body, ctx)

    def _condition(self, body, ctx, kind):
        for key, want in (('if', True), ('unless', False)):
            if key in body:
                v = str(self.subst(body[key], ctx)).strip().lower()
                if v not in ('true', 'false', '1', '0'):
                    raise LaunchError(f"{ctx.file}: {kind} '{key}: {body[key]}' gave '{v}': "
                                      "a condition must be true, false, 1 or 0")
                if (v in ('true', '1')) != want:
                    return False
        return True

    def _need(self, body, key, kind, ctx):
        if not isinstance(body, dict) or key not in body:
            raise LaunchError(f"{ctx.file}: {kind} needs '{key}'")
        return body[key]

    def do_arg(self, body, ctx):
        name = str(self._need(body, 'name', 'arg', ctx))
        decl = ArgDecl(name, body.get('default'), str(body.get('description', '')))
        self.result.args.append(decl)
        if name in ctx.configs:
            return                                            # given on the command line or by an include
        if decl.default is None:
            hint = f' ({decl.description})' if decl.description else ''
            raise LaunchError(f"{Path(ctx.file).name} needs the argument '{name}'{hint}: "
                              f'give it as {name}:=VALUE')
        ctx.configs[name] = str(self.subst(_text(decl.default), ctx))

    def do_let(self, body, ctx):
        name = str(self._need(body, 'name', 'let', ctx))
        ctx.configs[name] = str(self.subst(_text(self._need(body, 'value', 'let', ctx)), ctx))

    def do_push_ros_namespace(self, body, ctx):
        ns = str(self.subst(_text(self._need(body, 'namespace', 'push-ros-namespace', ctx)), ctx))
        ctx.namespace = _join_ns(ctx.namespace, ns)

    def do_group(self, body, ctx):
        if isinstance(body, dict):
            unknown = set(body) - {'scoped', 'forwarding', 'children', 'if', 'unless'}
            if unknown:
                raise LaunchError(f'{ctx.file}: group does not take {", ".join(sorted(unknown))}')
            children = body.get('children', [])
            scoped = _bool(body.get('scoped', True), 'group scoped', ctx)
        else:
            children, scoped = body, True
        if not isinstance(children, list):
            raise LaunchError(f'{ctx.file}: a group holds a list of actions')
        self.actions(children, ctx.child() if scoped else ctx)

    def do_include(self, body, ctx):
        path = self.subst(_text(self._need(body, 'file', 'include', ctx)), ctx)
        inner = ctx.child(file=path)
        args = body.get('arg') or []
        pairs = args.items() if isinstance(args, dict) else [(a.get('name'), a.get('value')) for a in args]
        for name, value in pairs:
            inner.configs[str(name)] = str(self.subst(_text(value), ctx))
        self.run_file(path, inner)

    def do_node(self, body, ctx):
        unknown = set(body) - NODE_KEYS
        if unknown:
            raise LaunchError(f'{ctx.file}: node does not take {", ".join(sorted(unknown))} '
                              f'(supported: {", ".join(sorted(NODE_KEYS))})')
        pkg = self.subst(str(self._need(body, 'pkg', 'node', ctx)), ctx)
        exe = self.subst(str(self._need(body, 'exec', 'node', ctx)), ctx)
        cmd = [self.executable(pkg, exe)]
        cmd += shlex.split(self.subst(str(body.get('args', '')), ctx))
        ros = []
        name = self.subst(str(body['name']), ctx) if 'name' in body else ''
        if name:
            ros += ['-r', f'__node:={name}']
        ns = _join_ns(ctx.namespace, self.subst(str(body.get('namespace', '')), ctx))
        if ns not in ('', '/'):
            ros += ['-r', f'__ns:={ns}']
        for p in body.get('param') or []:
            ros += self._param(p, '', ctx)
        for r in body.get('remap') or []:
            if not isinstance(r, dict) or 'from' not in r or 'to' not in r:
                raise LaunchError(f"{ctx.file}: a remap has 'from' and 'to', not {r!r}")
            ros += ['-r', f'{self.subst(str(r["from"]), ctx)}:={self.subst(str(r["to"]), ctx)}']
        ros += shlex.split(self.subst(str(body.get('ros_args', '')), ctx))
        if ros:
            cmd += ['--ros-args', *ros]
        on_exit = self.subst(str(body.get('on_exit', '')), ctx)
        if on_exit not in ('', 'shutdown'):
            raise LaunchError(f"{ctx.file}: node on_exit '{on_exit}': this workspace supports 'shutdown'")
        self.count += 1
        self.result.processes.append(ProcessSpec(
            label=f'{exe}-{self.count}', cmd=cmd,
            node_name=(ns.rstrip('/') + '/' + name) if name else '',
            respawn=_bool(self.subst(body.get('respawn', False), ctx), 'node respawn', ctx),
            respawn_delay=float(self.subst(body.get('respawn_delay', 0.0), ctx)),
            shutdown_on_exit=on_exit == 'shutdown'))

    def _param(self, p, prefix, ctx):
        if not isinstance(p, dict):
            raise LaunchError(f"{ctx.file}: a param is 'name' with 'value' (or 'param'), or 'from', not {p!r}")
        if 'from' in p:
            path = self.subst(str(p['from']), ctx)
            if not os.path.isfile(path):
                raise LaunchError(f'{ctx.file}: parameter file {path} not found')
            return ['--params-file', path]
        name = prefix + str(self.subst(str(self._need(p, 'name', 'param', ctx)), ctx))
        if 'param' in p:
            return [a for q in p['param'] for a in self._param(q, name + '.', ctx)]
        value = p.get('value')
        if value is None:
            raise LaunchError(f"{ctx.file}: param '{name}' needs a value")
        return ['-p', f'{name}:={_param_text(self.subst_deep(value, ctx))}']

    def subst_deep(self, value, ctx):
        if isinstance(value, list):
            return [self.subst_deep(v, ctx) for v in value]
        return self.subst(value, ctx)


def _text(value):
    """A YAML scalar as launch sees an attribute: text (true -> 'true', 2.0 -> '2.0')."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    return str(value)


def _param_text(value):
    """A parameter value as `-p NAME:=VALUE` text, which rcl reads as YAML (as launch_ros types it)."""
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(json.dumps(v) if isinstance(v, str) else _param_text(v) for v in value) + ']'
    return _text(value) if isinstance(value, bool) else repr(value)


def _bool(value, what, ctx):
    if isinstance(value, bool):
        return value
    v = str(value).strip().lower()
    if v not in ('true', 'false', '1', '0'):
        raise LaunchError(f"{ctx.file}: {what} must be true or false, not '{value}'")
    return v in ('true', '1')


def _join_ns(base, ns):
    """launch_ros's rule: an absolute namespace replaces the pushed one, a relative one goes under it."""
    if not ns:
        return base
    if ns.startswith('/'):
        full = ns
    else:
        full = (base.rstrip('/') if base else '') + '/' + ns
    full = '/' + '/'.join(part for part in full.split('/') if part)
    return full


_EVAL_NAMES = {'math': math, 'True': True, 'False': False, 'float': float, 'int': int, 'str': str,
               'abs': abs, 'min': min, 'max': max}


def _safe_eval(expr, file):
    """$(eval EXPR): launch evaluates a Python expression (with math); here only expressions, no calls
    beyond a few builtins."""
    try:
        tree = ast.parse(expr, mode='eval')
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr.startswith('_'):
                raise ValueError('private attribute')
        return str(eval(compile(tree, '<eval>', 'eval'), {'__builtins__': {}}, dict(_EVAL_NAMES)))
    except Exception as e:  # noqa: BLE001 - any bad expression: one line naming it
        raise LaunchError(f"{file}: $(eval '{expr}') failed: {type(e).__name__}: {e}") from None


def load(path, cli_args=(), executable=default_executable, share=default_share, environ=None):
    """The processes `ros2 launch` would start for the file at `path` given `name:=value` pairs.

    Raises LaunchError for a file it cannot run, a missing required argument, or an argument that
    neither the file nor its includes declare (a typo would otherwise silently keep a default)."""
    cli = dict(cli_args)
    missing = [a for a in declared_args(path) if a.default is None and a.name not in cli]
    if missing:                                     # all of them at once, not one per try
        raise LaunchError(f'{Path(path).name} needs the argument' + ('s ' if len(missing) > 1 else ' ')
                          + ', '.join(f"'{a.name}'" + (f' ({a.description})' if a.description else '')
                                      for a in missing)
                          + ': give ' + ' '.join(f'{a.name}:=VALUE' for a in missing))
    loader = _Loader(cli, executable, share, environ)
    loader.run_file(path, _Context(dict(cli), '', str(path)))
    declared = {a.name for a in loader.result.args}
    unknown = [n for n in cli if n not in declared]
    if unknown:
        import difflib
        close = difflib.get_close_matches(unknown[0], sorted(declared), n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ''
        raise LaunchError(f"{Path(path).name} has no argument '{unknown[0]}'{hint}; it takes: "
                          f'{", ".join(sorted(declared)) or "none"}')
    return loader.result


def declared_args(path, share=default_share):
    """The arguments the file itself declares, without evaluating it (ros2 launch --show-args)."""
    try:
        doc = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return []                                   # load() says what is wrong with it
    out = []
    for item in doc.get('launch') or []:
        if isinstance(item, dict) and isinstance(item.get('arg'), dict):
            a = item['arg']
            out.append(ArgDecl(str(a.get('name')), a.get('default'), str(a.get('description', ''))))
    return out


def parse_cli_args(words):
    """['model:=m.npz', ...] -> [('model', 'm.npz'), ...]; LaunchError for a word without ':='."""
    out = []
    for w in words:
        name, sep, value = w.partition(':=')
        if not sep or not name:
            raise LaunchError(f"launch arguments are NAME:=VALUE, not '{w}'")
        out.append((name, value))
    return out
