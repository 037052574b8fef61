"""A physically grounded simulator of the Chordata soft arm that stands in for its hardware."""
import dkmpc_common  # noqa: F401  (first: it pins the CPU kernels before numpy loads, dkmpc_common.cpu_kernels)
