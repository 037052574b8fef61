"""One floating-point path for training on every x86-64 CPU: the same seed gives the same model.

torch picks its kernels by the CPU it finds: ATen's vectorised loops (AVX2 or AVX-512), MKL's GEMM
and oneDNN by instruction set and vendor.  Each path rounds differently, and the differences grow over
9000 updates into another model: on one AMD EPYC (AVX-512) the demo's data trained deep-12966def41e9
with torch's own choice and deep-0e372c730856 on the AVX2 path, and the README's deep-d63329d12242
came from earlier machines.  AVX2 is the path every x86-64 CPU of the last ten years has, so training
pins it (set before torch is imported; a value the user set stays):

- ATEN_CPU_CAPABILITY=avx2: ATen's kernels;
- MKL_CBWR=AVX2: MKL's conditional numerical reproducibility, one code branch on any processor;
- ONEDNN_MAX_CPU_ISA=AVX2: oneDNN's primitives.

On that machine the AVX2 path was also the faster one (the demo's training 100 s -> 85 s).  ARM CPUs
and GPUs take other paths: their models differ, each deterministic on its own.
"""
import os
import sys

PINNED = {'ATEN_CPU_CAPABILITY': 'avx2', 'MKL_CBWR': 'AVX2', 'ONEDNN_MAX_CPU_ISA': 'AVX2'}


def pin_before_torch():
    """Set PINNED (where the user has not) if torch is not loaded yet; True if they can take effect."""
    if 'torch' in sys.modules:
        return False
    for name, value in PINNED.items():
        os.environ.setdefault(name, value)
    return True


def in_effect():
    """What torch runs on here, for the training report and the model's metadata: 'AVX2', 'AVX512', ..."""
    import torch
    return torch.backends.cpu.get_cpu_capability()
