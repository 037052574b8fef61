"""The workspace's ros2 launch: the YAML launch interpreter (tools/ros2lite/launch_file.py) and the
process supervisor (launch_run.py), without a graph; the shipped launch files read as they are installed."""
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tools'))
from ros2lite import launch_file as lf  # noqa: E402
from ros2lite.launch_file import LaunchError  # noqa: E402

ROS2 = ROOT / 'tools' / 'bin' / 'ros2'


def exe(pkg, name):
    return f'/prefix/lib/{pkg}/{name}'


def share(pkg):
    return f'/share/{pkg}'


def write(tmp_path, text, name='t.launch.yaml'):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def load(path, **cli):
    return lf.load(path, cli.items(), executable=exe, share=share, environ={'HOME_X': '/h'})


def test_a_node_becomes_the_command_launch_ros_builds(tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('x: {ros__parameters: {}}\n')
    f = write(tmp_path, f"""
        launch:
        - node:
            pkg: dkmpc_controller
            exec: mpc
            name: mpc2
            namespace: arm2
            args: --flag 'two words'
            param:
            - from: {params}
            - name: q
              value: [300.0, 1.0]
            - name: model
              value: m.npz
            - name: mtc
              param:
              - name: library
                value: /lib/x.so
            remap:
            - from: /chordata/tip
              to: /other/tip
            respawn: true
            respawn_delay: 2.5
        """)
    (p,) = load(f).processes
    assert p.cmd == ['/prefix/lib/dkmpc_controller/mpc', '--flag', 'two words', '--ros-args',
                     '-r', '__node:=mpc2', '-r', '__ns:=/arm2', '--params-file', str(params),
                     '-p', 'q:=[300.0, 1.0]', '-p', 'model:=m.npz', '-p', 'mtc.library:=/lib/x.so',
                     '-r', '/chordata/tip:=/other/tip']
    assert (p.label, p.node_name, p.respawn, p.respawn_delay) == ('mpc-1', '/arm2/mpc2', True, 2.5)


def test_args_defaults_cli_values_let_and_substitutions(tmp_path):
    f = write(tmp_path, """
        launch:
        - arg: {name: traj, default: O}
        - arg: {name: rtf, default: '1.0'}
        - let: {name: sim_time, value: "$(eval '$(var rtf) > 1.0')"}
        - let: {name: cfg, value: $(find-pkg-share dkmpc_controller)/config/mpc.yaml}
        - node:
            pkg: p
            exec: e
            param:
            - {name: trajectory, value: $(var traj)}
            - {name: use_sim_time, value: $(var sim_time)}
            - {name: cfg, value: $(var cfg)}
            - {name: home, value: $(env HOME_X)/x}
            - {name: other, value: "$(env NOPE 'fallback')"}
        """)
    cmd = load(f).processes[0].cmd
    assert cmd[cmd.index('--ros-args') + 1:] == [
        '-p', 'trajectory:=O', '-p', 'use_sim_time:=False', '-p', 'cfg:=/share/dkmpc_controller/config/mpc.yaml',
        '-p', 'home:=/h/x', '-p', 'other:=fallback']
    cmd = load(f, traj='T', rtf='4').processes[0].cmd
    assert 'trajectory:=T' in cmd and 'use_sim_time:=True' in cmd


def test_required_arguments_are_named_with_their_description_all_at_once(tmp_path):
    f = write(tmp_path, """
        launch:
        - arg: {name: port, description: the serial device}
        - arg: {name: lib}
        - arg: {name: ns, default: ''}
        """, 'robot.launch.yaml')
    with pytest.raises(LaunchError) as e:
        load(f)
    assert str(e.value) == ("robot.launch.yaml needs the arguments 'port' (the serial device), 'lib': "
                            'give port:=VALUE lib:=VALUE')
    with pytest.raises(LaunchError, match=r"has no argument 'prot' \(did you mean 'port'\?\)"):
        load(f, port='/dev/x', lib='l', prot='y')
    assert load(f, port='/dev/x', lib='l').processes == []


def test_a_group_pushes_its_namespace_and_scopes_its_lets(tmp_path):
    f = write(tmp_path, """
        launch:
        - arg: {name: namespace, default: ''}
        - let: {name: v, value: outer}
        - group:
          - push-ros-namespace: {namespace: $(var namespace)}
          - let: {name: v, value: inner}
          - node: {pkg: p, exec: a, name: a, param: [{name: v, value: $(var v)}]}
          - node: {pkg: p, exec: b, name: b, namespace: sub}
          - node: {pkg: p, exec: c, name: c, namespace: /abs}
        - group:
            scoped: true
            children:
            - push_ros_namespace: {namespace: other}
            - node: {pkg: p, exec: d, name: d}
        - node: {pkg: p, exec: e, name: e, param: [{name: v, value: $(var v)}]}
        """)
    names = lambda launch: [p.node_name for p in launch.processes]
    assert names(load(f)) == ['/a', '/sub/b', '/abs/c', '/other/d', '/e']
    launched = load(f, namespace='arm2')
    assert names(launched) == ['/arm2/a', '/arm2/sub/b', '/abs/c', '/other/d', '/e']
    assert 'v:=inner' in launched.processes[0].cmd and 'v:=outer' in launched.processes[-1].cmd
    assert '-r' in launched.processes[0].cmd and '__ns:=/arm2' in launched.processes[0].cmd
    assert not any(a.startswith('__ns:=') for a in load(f).processes[0].cmd)      # no namespace: none passed


def test_include_passes_its_args_and_the_command_line_reaches_the_inner_file(tmp_path):
    write(tmp_path, """
        launch:
        - arg: {name: who}
        - arg: {name: namespace, default: ''}
        - group:
          - push-ros-namespace: {namespace: $(var namespace)}
          - node: {pkg: p, exec: inner, name: $(var who)}
        """, 'inner.launch.yaml')
    f = write(tmp_path, """
        launch:
        - include:
            file: $(dirname)/inner.launch.yaml
            arg:
            - {name: who, value: first}
        - include:
            file: $(dirname)/inner.launch.yaml
            arg: {who: second}
        """)
    assert [p.node_name for p in load(f).processes] == ['/first', '/second']
    assert [p.node_name for p in load(f, namespace='arm2').processes] == ['/arm2/first', '/arm2/second']
    assert [p.label for p in load(f).processes] == ['inner-1', 'inner-2']


def test_if_and_unless(tmp_path):
    f = write(tmp_path, """
        launch:
        - arg: {name: viz, default: 'false'}
        - node: {pkg: p, exec: always}
        - node: {if: $(var viz), pkg: p, exec: viz}
        - node: {unless: $(var viz), pkg: p, exec: noviz}
        """)
    assert [p.label for p in load(f).processes] == ['always-1', 'noviz-2']
    assert [p.label for p in load(f, viz='true').processes] == ['always-1', 'viz-2']
    with pytest.raises(LaunchError, match="a condition must be true, false, 1 or 0"):
        load(f, viz='yes')


@pytest.mark.parametrize('text, message', [
    ('launch:\n- node: {pkg: p, exec: e, name: $(var nope)}\n', "launch configuration 'nope' does not exist"),
    ('launch:\n- node: {pkg: p, exec: e, name: $(command ls)}\n', "unsupported substitution '$(command ls)'"),
    ('launch:\n- executable: {cmd: ls}\n', "unsupported action 'executable'"),
    ('launch:\n- node: {pkg: p, exec: e, colour: red}\n', 'node does not take colour'),
    ('launch:\n- node: {pkg: p}\n', "node needs 'exec'"),
    ('launch:\n- node: {pkg: p, exec: e, param: [{from: /no/such.yaml}]}\n', 'parameter file /no/such.yaml not found'),
    ('nodes: []\n', "a mapping with a 'launch:' list"),
    ('launch:\n- include: {file: /no/such.launch.yaml}\n', 'launch file /no/such.launch.yaml not found'),
])
def test_what_it_cannot_run_is_refused_by_name(tmp_path, text, message):
    f = write(tmp_path, text)
    with pytest.raises(LaunchError) as e:
        load(f)
    assert message in str(e.value)


SHIPPED = {
    ('dkmpc_controller', 'sim.launch.yaml'): {'model': 'm.npz'},
    ('dkmpc_controller', 'control.launch.yaml'): {'model': 'm.npz', 'record': 'true'},
    ('chordata_driver', 'robot.launch.yaml'): {
        'serial_port': '/dev/ttyACM0', 'mtc_library': '/l.so', 'calibration_dir': '/c', 'marker_dir': '/m',
        'marker_name': 'tip', 'calibration': __file__},
    ('dkmpc_model', 'record.launch.yaml'): {'bag': 'bags/run1'},
}


@pytest.mark.parametrize('pkg, name', sorted(SHIPPED))
def test_the_installed_launch_files_read_with_the_real_executables(pkg, name):
    from ament_index_python.packages import get_package_share_directory
    path = Path(get_package_share_directory(pkg)) / 'launch' / name
    launch = lf.load(path, SHIPPED[pkg, name].items())
    assert launch.processes
    for p in launch.processes:
        assert os.access(p.cmd[0], os.X_OK), p.cmd
        for i, a in enumerate(p.cmd):
            if a == '--params-file':
                assert Path(p.cmd[i + 1]).is_file()


def test_the_sim_launch_starts_what_the_readme_starts_by_hand():
    from ament_index_python.packages import get_package_share_directory
    path = Path(get_package_share_directory('dkmpc_controller')) / 'launch' / 'sim.launch.yaml'
    procs = lf.load(path, [('model', 'm.npz'), ('namespace', 'arm2'), ('viz', 'true'), ('real_time_factor', '4')])
    assert [p.node_name for p in procs.processes] == ['/arm2/chordata_sim', '/arm2/encoder', '/arm2/mpc',
                                                      '/arm2/reference', '/arm2/viz']
    sim, enc, mpc, ref, viz = (p.cmd for p in procs.processes)
    assert 'real_time_factor:=4' in sim and 'model:=m.npz' in mpc and 'model:=m.npz' in enc
    assert all('use_sim_time:=True' in c for c in (enc, mpc, ref, viz))
    assert 'trajectory:=O' in ref


def test_robot_launch_has_no_default_for_the_hardware():
    r = subprocess.run([sys.executable, str(ROS2), 'launch', 'chordata_driver', 'robot.launch.yaml',
                        'serial_port:=/dev/x'], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    for name in ('mtc_library', 'calibration_dir', 'marker_dir', 'marker_name', 'calibration'):
        assert f"'{name}'" in r.stderr
    assert "'serial_port'" not in r.stderr


def test_ros2_launch_cli_usage_errors_exit_2():
    run = lambda *a: subprocess.run([sys.executable, str(ROS2), 'launch', *a], capture_output=True, text=True,
                                    timeout=60)
    r = run('dkmpc_controller', 'nope.launch.yaml')
    assert r.returncode == 2 and "file 'nope.launch.yaml' was not found" in r.stderr and 'sim.launch.yaml' in r.stderr
    r = run('dkmpc_controller', 'sim.launch.yaml', 'model=x')
    assert r.returncode == 2 and "NAME:=VALUE, not 'model=x'" in r.stderr
    r = run('dkmpc_controller', 'sim.launch.yaml', '-s')
    assert r.returncode == 0 and "    'model':" in r.stdout and "(default: 'O')" in r.stdout
    r = run('-p', 'dkmpc_controller', 'sim.launch.yaml', 'model:=m.npz')
    assert r.returncode == 0 and r.stdout.startswith('sim-1: ') and ' -p model:=m.npz' in r.stdout


# the supervisor ---------------------------------------------------------------------------------------

CHILD = '''
import signal, sys, time
name, log = sys.argv[1], sys.argv[2]
def stop(*_):
    time.sleep(0.2)                                   # the next one must wait for this one
    open(log, 'a').write(name + ' ' + repr(time.monotonic()) + '\\n')
    sys.exit(0)
signal.signal(signal.SIGINT, stop)
print(name, 'up', flush=True)
while True:
    time.sleep(0.05)
'''


def supervisor_proc(tmp_path, specs_code):
    """A supervisor in its own process (it installs signal handlers), its output in a pipe."""
    script = tmp_path / 'sup.py'
    script.write_text(textwrap.dedent(f'''
        import sys
        sys.path.insert(0, {str(ROOT / 'tools')!r})
        from ros2lite.launch_file import ProcessSpec
        from ros2lite.launch_run import Supervisor
        PY = {sys.executable!r}
        specs = {specs_code}
        sys.exit(Supervisor(specs, sigint_timeout=3.0, sigterm_timeout=2.0).run())
        '''))
    return subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def test_ctrl_c_stops_the_processes_one_at_a_time_last_started_first(tmp_path):
    (tmp_path / 'child.py').write_text(CHILD)
    log = tmp_path / 'stops.log'
    specs = '[' + ', '.join(f"ProcessSpec('{n}-{i + 1}', [PY, {str(tmp_path / 'child.py')!r}, '{n}', {str(log)!r}])"
                            for i, n in enumerate(['tracker', 'valves'])) + ']'
    sup = supervisor_proc(tmp_path, specs)
    deadline = time.monotonic() + 30
    lines = []
    while sum('up' in ln for ln in lines) < 2 and time.monotonic() < deadline:
        lines.append(sup.stdout.readline())
    os.killpg(sup.pid, signal.SIGINT)                      # what the terminal's Ctrl-C sends
    out = ''.join(lines) + sup.communicate(timeout=30)[0]
    assert sup.returncode == 0, out
    assert '[tracker-1] tracker up' in out and '[valves-2] valves up' in out          # prefixed output
    order = [ln.split()[0] for ln in log.read_text().splitlines()]
    assert order == ['valves', 'tracker'], out
    t = [float(ln.split()[1]) for ln in log.read_text().splitlines()]
    assert t[1] - t[0] >= 0.15                               # the tracker was signalled after the valves ended
    assert '[INFO] [valves-2]: process has finished cleanly' in out


def test_a_process_that_dies_is_reported_and_respawn_starts_it_again(tmp_path):
    counter = tmp_path / 'n'
    # the count is written to a temporary file and renamed: the test, polling it, never reads a half-written
    # one (write_text truncates first: a loaded machine once showed the poll an empty file)
    code = (f"import pathlib, sys; p = pathlib.Path({str(counter)!r}); n = int(p.read_text()) if p.exists() else 0; "
            "t = p.with_suffix('.tmp'); t.write_text(str(n + 1)); t.replace(p); print('run', n + 1, flush=True); "
            "sys.exit(3)")
    specs = (f"[ProcessSpec('dies-1', [PY, '-c', {code!r}], respawn=True, respawn_delay=0.2), "
             "ProcessSpec('once-2', [PY, '-c', 'import sys; sys.exit(5)'])]")
    sup = supervisor_proc(tmp_path, specs)
    deadline = time.monotonic() + 30
    while (not counter.exists() or int(counter.read_text()) < 3) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(sup.pid, signal.SIGINT)
    out = sup.communicate(timeout=30)[0]
    assert int(counter.read_text()) >= 3, out                     # started again, and again
    assert '[ERROR] [dies-1]: process has died [pid ' in out and 'exit code 3, cmd ' in out
    assert '[ERROR] [once-2]: process has died' in out and 'exit code 5' in out
    assert out.count('[ERROR] [once-2]') == 1                     # not respawned


def test_a_process_that_ends_while_another_ones_end_is_reported_is_still_respawned(tmp_path):
    """The interleaving the respawn test met once: once-2's end is being reported (its last lines read)
    when dies-1 ends.  The supervisor, polling every process for being alive, took dies-1 for one already
    reported and stopped without reporting or respawning it."""
    script = tmp_path / 'sup.py'
    script.write_text(textwrap.dedent(f'''
        import sys, threading, time
        sys.path.insert(0, {str(ROOT / 'tools')!r})
        from ros2lite.launch_file import ProcessSpec
        from ros2lite.launch_run import Supervisor
        PY = {sys.executable!r}

        class SlowReport(Supervisor):
            def _report_exit(self, proc):
                ended_cleanly = super()._report_exit(proc)
                if proc.spec.label == 'once-2':
                    time.sleep(1.0)                     # dies-1 ends meanwhile (0.3 s after its start)
                return ended_cleanly
        sup = SlowReport([ProcessSpec('dies-1', [PY, '-c', 'import sys, time; time.sleep(0.3); sys.exit(3)'],
                                      respawn=True, respawn_delay=0.2),
                          ProcessSpec('once-2', [PY, '-c', 'import sys; sys.exit(5)'])])
        threading.Timer(4.0, lambda: setattr(sup, 'stop_reason', 'SIGINT')).start()
        sys.exit(sup.run())
        '''))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60).stdout
    assert out.count('[INFO] [dies-1]: process started') >= 2, out              # respawned
    assert out.count('[ERROR] [dies-1]: process has died [pid ') >= 1, out
    assert out.count('[ERROR] [once-2]') == 1, out


@pytest.mark.slow
def test_on_exit_shutdown_ends_the_launch_and_a_failure_is_exit_1(tmp_path):
    (tmp_path / 'child.py').write_text(CHILD)
    log = tmp_path / 'stops.log'
    specs = (f"[ProcessSpec('recorder-1', [PY, {str(tmp_path / 'child.py')!r}, 'recorder', {str(log)!r}]), "
             "ProcessSpec('excite-2', [PY, '-c', 'import time; time.sleep(0.5)'], shutdown_on_exit=True)]")
    sup = supervisor_proc(tmp_path, specs)
    out = sup.communicate(timeout=30)[0]
    assert sup.returncode == 0, out
    assert 'excite-2 ended (on_exit: shutdown)' in out and log.read_text().startswith('recorder ')
    sup = supervisor_proc(tmp_path, "[ProcessSpec('bad-1', [PY, '-c', 'import sys; sys.exit(2)'])]")
    out = sup.communicate(timeout=30)[0]
    assert sup.returncode == 1 and 'exit code 2' in out
