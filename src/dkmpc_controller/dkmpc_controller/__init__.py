"""The DK-MPC controller node, reference trajectories and the paper's experiments."""
import dkmpc_common  # noqa: F401  (first: it pins the CPU kernels before numpy loads, dkmpc_common.cpu_kernels)
