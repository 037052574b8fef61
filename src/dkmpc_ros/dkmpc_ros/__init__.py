"""The ROS glue every dkmpc node uses (see README.md)."""
import dkmpc_common  # noqa: F401  (first: it pins the CPU kernels before numpy loads, dkmpc_common.cpu_kernels)
