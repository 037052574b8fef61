"""Training: the pipeline from bags to a model file, the deep and RBF fits, scoring.

torch's CPU kernels are pinned to one path before torch loads: dkmpc_common.cpu_kernels, which importing
this package (dkmpc_model) runs first."""
