"""Every test session keeps DDS on loopback and holds a domain id no concurrent run holds."""
import os
import subprocess
import sys
from pathlib import Path

import dkmpc_testing


def test_session_is_on_loopback_with_a_claimed_domain():
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 101


def test_concurrent_claims_get_different_ids():
    """A second process claims while this one holds its id: it must get another."""
    code = ('import dkmpc_testing; c = dkmpc_testing.claim_domain_id(); print(c.domain_id)')
    env = dict(os.environ, PYTHONPATH=str(Path(dkmpc_testing.__file__).parent))
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, env=env, timeout=30)
    assert r.returncode == 0, r.stderr
    assert int(r.stdout) != int(os.environ['ROS_DOMAIN_ID'])
