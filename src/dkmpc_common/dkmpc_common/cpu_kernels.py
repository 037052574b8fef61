"""One floating-point path on every x86-64 CPU: the same seed gives the same bag, model and figures.

numpy's BLAS (OpenBLAS), numpy's own loops and torch each pick their kernels by the CPU they find, and
each path rounds differently.  A difference in the last bit of one matrix product in the simulator
grows over a collection into another bag, and over 9000 updates into another model: the demo's recipe
and seed trained deep-0e372c730856 on an AMD EPYC with AVX-512 and deep-bebb6191b3b4 on one without
(torch on its AVX2 path both times).  Measured on the second: `collect_sim --tuples 3000` with
OpenBLAS's Sandybridge kernels instead of its Haswell ones wrote other tips from the second sample on.
So every dkmpc process pins the AVX2 path (x86-64-v3, which every x86-64 CPU of the last ten years
has), before numpy and torch load:

- OPENBLAS_CORETYPE=Haswell: OpenBLAS's AVX2 kernels (an AVX-512 CPU would take SkylakeX's);
- NPY_DISABLE_CPU_FEATURES=X86_V4 AVX512_ICL AVX512_SPR: numpy's loops without their AVX-512 versions;
- ATEN_CPU_CAPABILITY=avx2, MKL_CBWR=AVX2, ONEDNN_MAX_CPU_ISA=AVX2: torch's vector loops, MKL's GEMM
  (its conditional numerical reproducibility, one code branch on any processor) and oneDNN.

A value the user set stays.  A CPU without AVX2 and FMA (or not x86-64) is left to its own choice: the
pin would not run there.  Importing any dkmpc package pins (its ``__init__`` imports this module first);
a process that loaded numpy or torch before that keeps what they chose, and ``pin()`` says so.
"""
import os
import sys

NUMPY_PINS = {'OPENBLAS_CORETYPE': 'Haswell', 'NPY_DISABLE_CPU_FEATURES': 'X86_V4 AVX512_ICL AVX512_SPR'}
TORCH_PINS = {'ATEN_CPU_CAPABILITY': 'avx2', 'MKL_CBWR': 'AVX2', 'ONEDNN_MAX_CPU_ISA': 'AVX2'}
NEEDS = frozenset({'avx2', 'fma'})      # what the pinned kernels execute


def cpu_flags(path='/proc/cpuinfo'):
    """The CPU's feature flags (Linux), or an empty set where they cannot be read."""
    try:
        with open(path) as f:
            for line in f:
                if line.startswith('flags'):
                    return set(line.split(':', 1)[1].split())
    except OSError:
        pass
    return set()


def pins(flags=None, machine=None):
    """The variables to pin on this CPU (flags, machine: the CPU's, read here unless given): {} where the
    AVX2 path cannot run."""
    # os.uname, not platform.machine: the platform module costs every process 4 ms to import
    machine = (machine or (os.uname().machine if hasattr(os, 'uname') else '')).lower()
    if machine not in ('x86_64', 'amd64') or not NEEDS <= (cpu_flags() if flags is None else set(flags)):
        return {}
    return {**NUMPY_PINS, **TORCH_PINS}


def pin(flags=None, machine=None, loaded=None):
    """Set the pins (where the user has not) for the libraries not loaded yet (loaded: the modules loaded,
    sys.modules unless given); the names of the loaded ones, whose kernels are already chosen (empty: every
    pin can take effect)."""
    wanted = pins(flags, machine)
    loaded = sys.modules if loaded is None else loaded
    late = []
    for module, names in (('numpy', NUMPY_PINS), ('torch', TORCH_PINS)):
        if module in loaded:
            late.append(module)
            continue
        for name in names:
            if name in wanted:
                os.environ.setdefault(name, wanted[name])
    return late


def torch_in_effect():
    """What torch runs on here ('AVX2', 'AVX512', ...), for the training report and the model's metadata."""
    import torch
    return torch.backends.cpu.get_cpu_capability()
