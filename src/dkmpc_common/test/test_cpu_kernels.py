"""Every dkmpc process pins numpy's and torch's CPU kernels to one path before they load (cpu_kernels.py).

(On a CPU whose best path is AVX2 anyway, a probe cannot tell a pinned library from another by its
results: the tests check what each process was told, and that a user's choice reaches the library.)"""
import json
import os
import subprocess
import sys

import pytest

from dkmpc_common import cpu_kernels

ALL = {**cpu_kernels.NUMPY_PINS, **cpu_kernels.TORCH_PINS}
PACKAGES = ('dkmpc_common', 'dkmpc_ros', 'dkmpc_model', 'dkmpc_controller', 'chordata_sim', 'chordata_driver')
X86_V3 = {'sse4_2', 'avx', 'avx2', 'fma', 'bmi2'}


def probe(code, **env):
    clean = {k: v for k, v in os.environ.items() if k not in ALL}
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, env={**clean, **env},
                       timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.split('\n')[0]


def test_an_avx2_cpu_pins_every_library_and_another_cpu_nothing():
    assert cpu_kernels.pins(X86_V3, 'x86_64') == ALL
    assert cpu_kernels.pins(X86_V3 - {'fma'}, 'x86_64') == {}      # the Haswell kernels need FMA
    assert cpu_kernels.pins(X86_V3 - {'avx2'}, 'x86_64') == {}
    assert cpu_kernels.pins(X86_V3, 'aarch64') == {}
    assert ALL['OPENBLAS_CORETYPE'] == 'Haswell' and 'X86_V4' in ALL['NPY_DISABLE_CPU_FEATURES'].split()


def test_the_flags_come_from_cpuinfo(tmp_path):
    info = tmp_path / 'cpuinfo'
    info.write_text('processor\t: 0\nvendor_id\t: AuthenticAMD\nflags\t\t: fpu sse2 avx2 fma\nbugs\t\t: x\n')
    assert cpu_kernels.cpu_flags(str(info)) == {'fpu', 'sse2', 'avx2', 'fma'}
    assert cpu_kernels.cpu_flags(str(tmp_path / 'none')) == set()


@pytest.mark.skipif(not cpu_kernels.pins(), reason='the pin is for x86-64 CPUs with AVX2 and FMA; this one has none')
@pytest.mark.parametrize('package', PACKAGES)
def test_importing_any_package_pins_before_numpy_loads(package):
    got = probe(f'import json, os, {package}, numpy\nprint(json.dumps({{n: os.environ.get(n) for n in {sorted(ALL)!r}}}))')
    assert json.loads(got) == ALL


@pytest.mark.skipif(not cpu_kernels.pins(), reason='the pin is for x86-64 CPUs with AVX2 and FMA; this one has none')
def test_the_pins_reach_torch_and_a_users_choice_stays():
    code = 'import dkmpc_model, os, torch\nprint(torch.backends.cpu.get_cpu_capability(), os.environ["OPENBLAS_CORETYPE"])'
    assert probe(code) == 'AVX2 Haswell'
    assert probe(code, ATEN_CPU_CAPABILITY='default', OPENBLAS_CORETYPE='Sandybridge') == 'DEFAULT Sandybridge'


def test_too_late_for_a_library_already_loaded(monkeypatch):
    for name in ALL:
        monkeypatch.delenv(name, raising=False)
    # numpy loaded, as in a process that used it before importing dkmpc; torch not yet
    assert cpu_kernels.pin(X86_V3, 'x86_64', loaded={'numpy': sys.modules['os']}) == ['numpy']
    assert not any(name in os.environ for name in cpu_kernels.NUMPY_PINS)
    assert all(os.environ[name] == value for name, value in cpu_kernels.TORCH_PINS.items())
