"""Progress bars only on a terminal; a log file or a pipe gets a few plain lines (no carriage returns)."""
import fcntl
import io
import os
import pty
import struct
import subprocess
import termios

import pytest

import dkmpc_testing
from dkmpc_model import progress


class FakeTty(io.StringIO):
    def isatty(self):
        return True


def test_a_bar_on_a_terminal_lines_elsewhere():
    tty, log = FakeTty(), io.StringIO()
    for stream in (tty, log):
        b = progress.bar(1000, 'collect', unit='tuple', stream=stream, mininterval=0)
        for _ in range(1000):
            b.update(1)
        b.close()
    assert '\r' in tty.getvalue()
    lines = log.getvalue().splitlines()
    assert '\r' not in log.getvalue() and 2 <= len(lines) <= 11, lines
    assert lines[0].startswith('collect: 100/1000 tuples (10 %') and lines[-1].startswith('collect: 1000/1000')
    assert progress.iterate(range(3), stream=io.StringIO()) == range(3)       # training logs its own lines
    off = io.StringIO()
    progress.bar(10, 'x', enabled=False, stream=off).update(10)
    assert off.getvalue() == ''


def run(cmd, on_tty, cwd):
    """stdout and stderr of cmd, its stderr a pipe or a pseudo-terminal (as at a shell)."""
    if not on_tty:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=cwd)
        assert r.returncode == 0, r.stderr
        return r.stdout, r.stderr
    master, slave = pty.openpty()
    # a terminal of 80 columns: on a 0x0 one (a bare pty) tqdm draws nothing
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack('HHHH', 24, 80, 0, 0))
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=slave, cwd=cwd)
    os.close(slave)
    err = b''
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:                    # the child closed the terminal
            break
        if not chunk:
            break
        err += chunk
    out = p.communicate(timeout=300)[0]
    os.close(master)
    assert p.returncode == 0, err
    return out.decode(), err.decode(errors='replace')


@pytest.mark.slow
def test_collect_sim_and_train_draw_bars_only_on_a_terminal(tmp_path):
    collect = str(dkmpc_testing.executable_path('dkmpc_model', 'collect_sim'))
    train = str(dkmpc_testing.executable_path('dkmpc_model', 'train'))
    for on_tty in (False, True):
        bag = tmp_path / f'bag{on_tty}'
        _, err = run([collect, '--tuples', '2000', '--out', str(bag)], on_tty, tmp_path)
        assert ('\r' in err) == on_tty, err[-500:]
        if not on_tty:
            stages = [ln for ln in err.splitlines() if ln.startswith('collect_sim: ') and 'tuples (' in ln]
            assert 5 <= len(stages) <= 11 and stages[-1].startswith('collect_sim: 2000/2000'), err
        out, err = run([train, str(bag), '--out', str(tmp_path / f'm{on_tty}.npz'), '--epochs', '2', '--widths', '16',
                        '--latent', '4', '--threads', '1', '--patience', '5'], on_tty, tmp_path)
        assert ('\r' in err) == on_tty, err[-500:]
        assert [ln[:9] for ln in out.splitlines() if ln.startswith('epoch ')] == ['epoch   1', 'epoch   2']
        assert '\r' not in out
