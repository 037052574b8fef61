"""dkmpc_testing.without_dds_log: Fast DDS's own log lines go, a node's own lines stay."""
import dkmpc_testing

# as Fast DDS printed it in a graph run on 4 workers (colours included)
DDS_ERROR = ('\x1b[37;1m2026-12-25 03:22:35.439 \x1b[31;1m[\x1b[37;1mRTPS_TRANSPORT_SHM\x1b[31;1m Error] '
             '\x1b[37mFailed init_port fastrtps_port7002: open_and_lock_file failed\x1b[34;1m -> Function '
             '\x1b[36mopen_port_internal\x1b[m')
PLAIN_WARNING = '2026-12-25 03:22:35.439 [RTPS_MSG_OUT Warning] something -> Function send'
OURS = ("reference: ValueError: trajectory 'line.csv': point 0 at [0, 0, 448.5] m is outside the plausible "
        'volume [-0.6, -0.6, -0.3]..[0.6, 0.6, 0.8] m (millimetres read as metres?)')


def test_fast_dds_lines_are_dropped_and_the_nodes_own_lines_kept():
    text = '\n'.join([DDS_ERROR, OURS, PLAIN_WARNING, 'encoder: [ERROR] model file x.npz is missing'])
    assert dkmpc_testing.without_dds_log(text).splitlines() == [OURS, 'encoder: [ERROR] model file x.npz is missing']


def test_a_text_without_dds_lines_is_unchanged():
    assert dkmpc_testing.without_dds_log(OURS) == OURS
    assert dkmpc_testing.without_dds_log('') == ''


def test_the_verbs_swap_of_stdout_keeps_pythons_output_on_stdout_even_twice():
    """ros2lite.graph.dds_log_to_stderr: C-level writes to fd 1 go to stderr, Python's print to stdout,
    and a second call changes nothing (a second swap sent print to stderr as well)."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    tools = Path(__file__).resolve().parents[1] / 'tools'
    code = ('import os; from ros2lite import graph; graph.dds_log_to_stderr(); graph.dds_log_to_stderr(); '
            'os.write(1, b"from C\\n"); print("answer")')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=30,
                       env={**os.environ, 'PYTHONPATH': str(tools)})
    assert r.returncode == 0, r.stderr
    assert r.stdout == 'answer\n' and r.stderr == 'from C\n', (r.stdout, r.stderr)
