"""Process.stop ends a child with SIGINT even when this process was started with SIGINT ignored
(a shell's background job, a CI runner): the child must not inherit the ignored signal."""
import signal
import sys
import time

import pytest

from dkmpc_ros.processes import Process, sigint_as_ctrl_c

# the child reports its SIGINT disposition, then waits to be interrupted
CHILD = ('import signal, sys, time\n'
         'print("ignored" if signal.getsignal(signal.SIGINT) is signal.SIG_IGN else "handled", flush=True)\n'
         'try:\n'
         '    time.sleep(60)\n'
         'except KeyboardInterrupt:\n'
         '    sys.exit(3)\n')


@pytest.fixture
def sigint_ignored():
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def test_a_child_started_with_sigint_ignored_still_stops_on_sigint(tmp_path, sigint_ignored):
    proc = Process([sys.executable, '-c', CHILD], tmp_path / 'child.log')
    said, end = [], time.monotonic() + 20
    while time.monotonic() < end and not said:
        said = proc.output().split()
        time.sleep(0.05)
    rc = proc.stop(timeout=5.0)
    assert said == ['handled'], proc.output()
    assert rc == 3, f'the child ended with {rc} (-9: SIGKILL after it ignored SIGINT)'


def test_sigint_as_ctrl_c_leaves_a_handler_that_is_set_alone():
    def mine(*_):
        pass
    old = signal.signal(signal.SIGINT, mine)
    try:
        sigint_as_ctrl_c()
        assert signal.getsignal(signal.SIGINT) is mine
    finally:
        signal.signal(signal.SIGINT, old)
