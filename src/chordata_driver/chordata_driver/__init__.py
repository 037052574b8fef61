"""Drivers of the real Chordata arm: the MicronTracker tracker node and the nine-channel valve driver."""
import dkmpc_common  # noqa: F401  (first: it pins the CPU kernels before numpy loads, dkmpc_common.cpu_kernels)
