"""Training pins torch's CPU kernels to one path before torch loads (training/numerics.py).

(On a CPU whose best path is AVX2 anyway, the first test cannot tell a pinned process from another.)"""
import os
import subprocess
import sys

from dkmpc_model.training import numerics

PROBE = ('import os, dkmpc_model.train_cli, torch\n'
         'print(torch.backends.cpu.get_cpu_capability(), os.environ.get("MKL_CBWR"), '
         'os.environ.get("ONEDNN_MAX_CPU_ISA"))\n')


def probe(**env):
    clean = {k: v for k, v in os.environ.items() if k not in numerics.PINNED}
    r = subprocess.run([sys.executable, '-c', PROBE], capture_output=True, text=True, env={**clean, **env},
                       timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.split()


def test_the_train_command_runs_torch_on_the_avx2_path():
    assert probe() == ['AVX2', 'AVX2', 'AVX2']


def test_a_kernel_path_the_user_chose_stays():
    assert probe(ATEN_CPU_CAPABILITY='default')[0] == 'DEFAULT'


def test_too_late_once_torch_is_loaded(monkeypatch):
    import torch  # noqa: F401 - loaded, as in a process that used torch before training
    for name in numerics.PINNED:
        monkeypatch.delenv(name, raising=False)
    assert numerics.pin_before_torch() is False
    assert not any(name in os.environ for name in numerics.PINNED)
