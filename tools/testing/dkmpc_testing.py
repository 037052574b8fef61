"""Helpers for the workspace's tests: domain ids, processes, spinning until a condition.

Tests that need several processes start the installed executables with subprocess (what
launch_testing would do on a full ROS install) and talk to them over DDS on loopback.
"""
import fcntl
import hashlib
import os
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

LOCK_DIR = Path(os.environ.get('DKMPC_LOCK_DIR', '/tmp/dkmpc-domain-locks'))
REPO = Path(__file__).resolve().parents[2]
BENCHMARKS = REPO / 'benchmarks'
# Session fixtures that take tens of seconds (a collected bag, a trained model) are kept here, one
# folder per digest of the sources that make them, so the unit and the graph lanes of one suite and
# the next run build each once; a change to any of those sources builds it again.
FIXTURE_CACHE = Path(os.environ.get('DKMPC_TEST_CACHE', REPO / 'runs' / 'cache' / 'test-fixtures'))


# a line of Fast DDS's own log ("... [RTPS_TRANSPORT_SHM Error] Failed init_port ..."), colours and all
_DDS_LOG_LINE = re.compile(r'\[(\x1b\[[0-9;]*m)*[A-Z][A-Z0-9_]*(\x1b\[[0-9;]*m)* (Error|Warning)\]')


def without_dds_log(text):
    """`text` without Fast DDS's own log lines: a node's refusal is judged on what the node printed.  Fast
    DDS may log a transient shared-memory error as a participant starts while many others do
    (eProsima/Fast-DDS#6117, seen with the graph suite on 4 workers)."""
    return '\n'.join(line for line in text.splitlines() if not _DDS_LOG_LINE.search(line))


def load_benchmark(name):
    """benchmarks/bench_<name>.py as a module (benchmarks/ importable while it loads: a bench may import
    another), for tests of a bench's pure logic."""
    import importlib.util
    import sys
    sys.path.insert(0, str(BENCHMARKS))
    try:
        spec = importlib.util.spec_from_file_location(f'bench_{name}', BENCHMARKS / f'bench_{name}.py')
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(BENCHMARKS))
    return mod


def write_rbf_artifact(path, n_c=5, seed=0):
    """A small random (stable) RBF Koopman model file over the simulator's tip box, saved at ``path``:
    a real artifact for graph tests of the mpc that do not need it to track well (seconds, no training)."""
    import numpy as np

    from dkmpc_model.models.koopman_model import KoopmanModel
    rng = np.random.default_rng(seed)
    nz = 3 + n_c
    A = rng.standard_normal((nz, nz))
    A = 0.9 * A / max(abs(np.linalg.eigvals(A)))
    B = 0.2 * rng.standard_normal((nz, 9))
    C = np.hstack([np.eye(3), np.zeros((3, n_c))])
    m = KoopmanModel.rbf(rng.uniform(-1, 1, (n_c, 3)), 0.5, A, B, C,
                         (np.array([-0.05, -0.05, 0.38]), np.array([0.05, 0.05, 0.45])),
                         (np.zeros(9), np.full(9, 40.0)))
    m.save(str(path))
    return m


@dataclass
class DomainClaim:
    domain_id: int
    lock_file: object


def claim_domain_id(first=1, last=101):
    """Claim a ROS_DOMAIN_ID no other test run on this machine holds (released at exit)."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    start = os.getpid() % (last - first + 1)
    for i in range(last - first + 1):
        did = first + (start + i) % (last - first + 1)
        f = open(LOCK_DIR / f'{did}.lock', 'w')
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        f.write(str(os.getpid()))
        f.flush()
        return DomainClaim(did, f)
    raise RuntimeError(f'no free ROS_DOMAIN_ID in {first}..{last} (locks in {LOCK_DIR})')


def source_digest(packages, *extra):
    """A digest of the non-test sources (.py, .yaml, .msg, .srv, .xml) of src/PKG for each of
    `packages`, and of `extra` (arguments, versions): what a cached fixture depends on."""
    h = hashlib.sha256()
    for pkg in packages:
        base = REPO / 'src' / pkg
        for f in sorted(base.rglob('*')):
            rel = f.relative_to(base)
            if (f.is_file() and f.suffix in ('.py', '.yaml', '.msg', '.srv', '.xml')
                    and 'test' not in rel.parts and '__pycache__' not in rel.parts):
                h.update(f'{pkg}/{rel}\0'.encode() + f.read_bytes() + b'\0')
    for e in extra:
        h.update(f'{e}\0'.encode())
    return h.hexdigest()[:16]


def cached_fixture(name, key, build, keep_unused_s=86400.0):
    """The folder FIXTURE_CACHE/NAME-KEY, made by build(folder) the first time (under a lock, so
    concurrent test runs build it once; a build that failed or was cut off is built again).  Each use
    marks it used; a build removes the other NAME-* folders unused for keep_unused_s (a day), so
    edits to the sources do not pile them up."""
    FIXTURE_CACHE.mkdir(parents=True, exist_ok=True)
    folder = FIXTURE_CACHE / f'{name}-{key}'
    done = folder / '.complete'
    with open(FIXTURE_CACHE / f'{name}-{key}.lock', 'w') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if done.exists():
            done.touch()
            return folder
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir()
        build(folder)
        done.write_text('')
    for old in FIXTURE_CACHE.glob(f'{name}-*/.complete'):
        if old != done and time.time() - old.stat().st_mtime > keep_unused_s:
            shutil.rmtree(old.parent, ignore_errors=True)
            (FIXTURE_CACHE / f'{old.parent.name}.lock').unlink(missing_ok=True)
    return folder


def _run_model_tool(cwd, exe, *args):
    """Run an installed dkmpc_model executable (as `ros2 run` would); it must exit 0."""
    import subprocess

    from dkmpc_ros.processes import executable_path
    cmd = [str(executable_path('dkmpc_model', exe)), *map(str, args)]
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f'{cmd} failed:\n{r.stdout}\n{r.stderr}'
    return r


def _fixture_key(*args):
    """What a cached bag or model depends on: the packages that collect and train, the arguments, and
    the versions of the libraries that compute them (cached_fixture)."""
    from importlib.metadata import version
    return source_digest(('chordata_sim', 'dkmpc_model', 'dkmpc_common', 'dkmpc_ros', 'dkmpc_msgs'),
                         *args, version('numpy'), version('torch'))


def small_bag():
    """The tests' small simulator dataset: 8,000 tuples from `collect_sim` (seed 3), built once per
    digest of its sources (cached_fixture); the path of the bag (conftest's `small_bag`)."""
    args = ('--tuples', 8000, '--seed', 3, '--no-progress')
    d = cached_fixture('small_bag', _fixture_key(*args), lambda d: _run_model_tool(
        d, 'collect_sim', '--out', d / 'bag', *args))
    return d / 'bag'


def small_models():
    """The small bag and a deep model trained on it (20 epochs, one thread), built once per digest like the
    bag: {'bag': path, 'deep': path} (conftest's `small_models`).  `./dkmpc test` builds them beside the
    lint stage (`python tools/testing/dkmpc_testing.py`), so the unit tests find them made."""
    bag = small_bag()
    args = ('--kind', 'deep', '--no-progress', '--epochs', 20, '--threads', 1)
    d = cached_fixture('small_models', _fixture_key(bag, *args), lambda d: _run_model_tool(
        d, 'train', bag, '--out', d / 'deep.npz', *args))
    return {'bag': bag, 'deep': d / 'deep.npz'}


def pyelastica_stepper(arm):
    """PyElastica's own stepping of a RodArm's rod (PositionVerlet on a collection with OneEndFixedBC,
    GravityForces and AnalyticalLinearDamper): (collection, stepper), what rod_kernels.advance is
    checked against, to the bit (test_rod_plant)."""
    import elastica as ea

    class Collection(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
        pass
    sim = Collection()
    sim.append(arm.rod)
    sim.constrain(arm.rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,),
                                 constrained_director_idx=(0,))
    sim.add_forcing_to(arm.rod).using(ea.GravityForces, acc_gravity=arm.gravity)
    sim.dampen(arm.rod).using(ea.AnalyticalLinearDamper, uniform_damping_constant=arm.alpha,
                              time_step=arm.dt)
    sim.finalize()
    return sim, ea.PositionVerlet()


def compile_rod_kernels():
    """Compile (or load from numba's disk cache) the rod's kernels and PyElastica's stepper of the same
    rod: about 30 s on one core the first time on a machine, which `./dkmpc test` spends beside the
    lint stage instead of inside one unit-test worker."""
    import numpy as np

    from chordata_sim.config import N_CHANNELS, SimConfig
    from chordata_sim.rod_arm import RodArm
    arm = RodArm(SimConfig())
    arm.run(1, arm.rest_curvature(np.zeros(N_CHANNELS)))
    theirs = RodArm(SimConfig())
    sim, stepper = pyelastica_stepper(theirs)
    stepper.step(sim, 0.0, theirs.dt)
    return 'rod kernels compiled'


def __getattr__(name):
    """Process and executable_path: the one process harness (dkmpc_ros.processes), loaded on use so
    that claiming a domain id works before the workspace is built."""
    if name in ('Process', 'executable_path'):
        from dkmpc_ros import processes
        return getattr(processes, name)
    raise AttributeError(name)


def spin_until(node, predicate, timeout, period=0.01, others=()):
    """Spin `node` (and `others`, e.g. a node under test in this process) until predicate() is true;
    returns whether it became true in time."""
    import rclpy
    executor = rclpy.executors.SingleThreadedExecutor(context=node.context)
    nodes = [node, *others]
    for n in nodes:
        executor.add_node(n)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            executor.spin_once(timeout_sec=period)
        return bool(predicate())
    finally:
        for n in nodes:
            executor.remove_node(n)


def call_service(node, client, request, timeout=30.0, tries=3, retry_after=5.0):
    """Send an idempotent request and spin for its answer; the response. A service is discovered as soon
    as its request reader matches this client, which can be before its response writer has matched
    this client's reader: that first answer is lost (seen under load in CI), so the request goes again
    after `retry_after` s without one, the last try waiting `timeout`."""
    assert client.wait_for_service(timeout_sec=timeout), f'{client.srv_name} not available'
    for k in range(tries):
        future = client.call_async(request)
        if spin_until(node, future.done, timeout if k == tries - 1 else retry_after):
            return future.result()
        client.remove_pending_request(future)
    raise AssertionError(f'{client.srv_name}: no response to {tries} requests')


def spin_both(node, other, predicate, timeout):
    """spin_until with a second node (the node under test, created in the test process)."""
    return spin_until(node, predicate, timeout, others=[other])


def node_params(**kw):
    """Parameter overrides for a node built in-process: a__b=1 -> Parameter('a.b', value=1)."""
    from rclpy.parameter import Parameter
    return [Parameter(k.replace('__', '.'), value=v) for k, v in kw.items()]


def spin_for(node, seconds):
    spin_until(node, lambda: False, seconds)


def wait_for_subscribers(node, publisher, count=1, timeout=10.0):
    return spin_until(node, lambda: publisher.get_subscription_count() >= count, timeout)


def wait_for_publishers(node, topic, count=1, timeout=10.0):
    return spin_until(node, lambda: node.count_publishers(topic) >= count, timeout)


if __name__ == '__main__':
    import sys
    if sys.argv[1:] == ['rod-kernels']:
        print(compile_rod_kernels())
    else:
        print(f"test fixtures ready: {small_models()['deep']}")
