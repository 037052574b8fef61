"""Two processes exchange every dkmpc_msgs type over DDS on loopback and use the encoder service."""
import json
import os
from pathlib import Path

import pytest

import dkmpc_testing

HELPERS = Path(__file__).parent / 'helpers'
N = 30


@pytest.mark.graph
def test_custom_types_and_services_cross_processes(tmp_path):
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    talker = dkmpc_testing.Process.start_script(HELPERS / 'interfaces_talker.py', [str(N)], tmp_path)
    listener = dkmpc_testing.Process.start_script(HELPERS / 'interfaces_listener.py', [str(N)], tmp_path)
    try:
        assert listener.wait(timeout=60) == 0, listener.output()
    finally:
        talker.stop()
        listener.stop()
    lines = [ln for ln in listener.output().splitlines() if ln.startswith('{')]
    assert lines, listener.output()
    out = json.loads(lines[-1])
    assert out['counts'] == {'cmd': N, 'state': N, 'status': N}
    assert out['first_cmd'] == [0.0] * 9
    assert out['last_status'] == ['test', N - 1]
    assert out['encode'] == {'success': True, 'latent': [1.0, 2.0, 3.0, 2.0, -1.0, 0.5, 0.0, -0.5],
                             'dim': 4, 'model_id': 'toy-model'}
    assert out['decode'] == {'success': True, 'points': [[1.0, 2.0, 3.0], [-1.0, 0.5, 0.0]]}
