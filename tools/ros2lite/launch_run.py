"""Start and supervise the processes of a launch file (launch_file.ProcessSpec), as ros2 launch does.

No rclpy.  Every line a process writes is printed as ``[LABEL] line`` (the label coloured per process on
a terminal), and what happens to the processes as ros2 launch reports it (``[INFO] [sim-1]: process
started with pid [N]``, ``process has finished cleanly``, ``[ERROR] [mpc-4]: process has died [pid N,
exit code 2, cmd '...']``).  A process with ``respawn`` is started again after ``respawn_delay``; one
with ``on_exit: shutdown`` ends the launch when it ends.

Stopping (Ctrl-C, SIGTERM, SIGHUP, or a shutdown): the processes are stopped one at a time in the
reverse order of their start, each with SIGINT, then SIGTERM, then SIGKILL if it does not end in time,
so the file decides the order: a driver started last (the valves in robot.launch.yaml) is stopped
first and vents before anything else goes.  Each child runs in its own session, so the terminal's
Ctrl-C reaches only this supervisor and the order holds (ros2 launch proper signals them all at once).
"""
import os
import shlex
import signal
import subprocess
import sys
import threading
import time

COLOURS = ('\033[32m', '\033[34m', '\033[35m', '\033[36m', '\033[33m', '\033[91m', '\033[92m', '\033[94m')
RESET = '\033[0m'


def use_colour(out):
    forced = os.environ.get('RCUTILS_COLORIZED_OUTPUT')
    if forced in ('0', '1'):
        return forced == '1'
    return hasattr(out, 'isatty') and out.isatty()


class _Proc:
    def __init__(self, spec, colour):
        self.spec, self.colour = spec, colour
        self.popen = None
        self.reader = None
        self.respawn_at = None
        self.stopping = False
        self.reported = False        # its end said ("process has died ...") and acted on, once per start

    @property
    def alive(self):
        return self.popen is not None and self.popen.poll() is None


class Supervisor:
    def __init__(self, specs, out=None, env=None, sigint_timeout=5.0, sigterm_timeout=5.0):
        self.out = out or sys.stdout
        self.colour = use_colour(self.out)
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault('PYTHONUNBUFFERED', '1')           # a piped Python child would hold its prints
        if self.colour:
            self.env.setdefault('RCUTILS_COLORIZED_OUTPUT', '1')
        self.procs = [_Proc(s, COLOURS[i % len(COLOURS)] if self.colour else '') for i, s in enumerate(specs)]
        self.sigint_timeout, self.sigterm_timeout = sigint_timeout, sigterm_timeout
        self.lock = threading.Lock()
        self.stop_reason = None
        self.failed = False

    # output -----------------------------------------------------------------------------------
    def say(self, level, who, text):
        with self.lock:
            self.out.write(f'[{level}] [{who}]: {text}\n')
            self.out.flush()

    def _pump(self, proc, stream):
        prefix = f'{proc.colour}[{proc.spec.label}]{RESET if proc.colour else ""} '
        for raw in iter(stream.readline, b''):
            line = raw.decode(errors='replace').rstrip('\n')
            with self.lock:
                self.out.write(prefix + line + '\n')
                self.out.flush()
        stream.close()

    # processes --------------------------------------------------------------------------------
    def start(self, proc):
        try:
            proc.popen = subprocess.Popen(proc.spec.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL, env=self.env, start_new_session=True)
        except OSError as e:
            self.say('ERROR', proc.spec.label, f'could not start {proc.spec.cmd[0]}: {e}')
            self.failed = True
            return
        proc.stopping, proc.reported = False, False
        proc.reader = threading.Thread(target=self._pump, args=(proc, proc.popen.stdout), daemon=True)
        proc.reader.start()
        self.say('INFO', proc.spec.label, f'process started with pid [{proc.popen.pid}]')

    def _report_exit(self, proc):
        proc.reported = True
        if proc.reader is not None:
            proc.reader.join(timeout=2.0)          # its last lines before the verdict
        rc, pid = proc.popen.returncode, proc.popen.pid
        if rc == 0 or (proc.stopping and rc in (-signal.SIGINT, -signal.SIGTERM)):
            self.say('INFO', proc.spec.label, f'process has finished cleanly [pid {pid}]')
            return True
        self.say('ERROR', proc.spec.label, f"process has died [pid {pid}, exit code {rc}, "
                 f"cmd '{shlex.join(proc.spec.cmd)}']")
        return False

    def _on_signal(self, signum, _frame):
        if self.stop_reason is None:
            self.stop_reason = signal.Signals(signum).name

    def run(self):
        """Start everything, supervise until a signal, a shutdown or the end of every process; the exit
        code (0 after Ctrl-C; 1 when a process died on its own)."""
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        try:
            for p in self.procs:
                if self.stop_reason:
                    break
                self.start(p)
            self._supervise()
            self._stop_all()
        finally:
            for s, h in old.items():
                signal.signal(s, h)
        return 1 if self.failed else 0

    def _supervise(self):
        while self.stop_reason is None:
            now = time.monotonic()
            waiting = False
            for p in self.procs:
                if p.popen is None:
                    continue
                if p.respawn_at is not None:
                    waiting = True
                    if now >= p.respawn_at:
                        p.respawn_at = None
                        self.start(p)
                    continue
                # by its own flag, not by returncode: `alive` below polls too, and a process that ended
                # between this look and that one was never reported nor respawned (the supervisor
                # took it for done and stopped, in one run of the respawn test)
                if not p.reported and p.popen.poll() is not None:
                    if not self._report_exit(p):
                        self.failed = True
                    if p.spec.shutdown_on_exit:
                        self.say('INFO', 'launch', f'{p.spec.label} ended (on_exit: shutdown): stopping the rest')
                        self.stop_reason = 'on_exit'
                        return
                    if p.spec.respawn:
                        p.respawn_at = now + p.spec.respawn_delay
                        waiting = True
            if not waiting and all(p.popen is None or p.reported for p in self.procs):
                return
            time.sleep(0.05)

    def _stop_all(self):
        if self.stop_reason in ('SIGINT', 'SIGTERM', 'SIGHUP'):
            self.say('WARNING', 'launch', f'user interrupted ({self.stop_reason}): stopping the processes '
                     'in the reverse order of their start')
            self.failed = False                      # asked to stop: a clean end
        for p in reversed(self.procs):
            p.respawn_at = None
            if not p.alive:
                if p.popen is not None and not p.reported:
                    self._report_exit(p)
                continue
            p.stopping = True
            for sig, timeout in ((signal.SIGINT, self.sigint_timeout), (signal.SIGTERM, self.sigterm_timeout),
                                 (signal.SIGKILL, 5.0)):
                self.say('INFO', p.spec.label, f"sending signal '{sig.name}' to process[{p.spec.label}]")
                try:
                    (os.killpg if sig == signal.SIGKILL else os.kill)(p.popen.pid, sig)
                except ProcessLookupError:
                    pass
                try:
                    p.popen.wait(timeout=timeout)
                    break
                except subprocess.TimeoutExpired:
                    continue
            if not self._report_exit(p) and self.stop_reason == 'on_exit':
                self.failed = True
