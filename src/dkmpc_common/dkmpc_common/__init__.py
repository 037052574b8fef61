"""The rclpy-free code every dkmpc package shares: settings dataclasses, parameter files, --help, message
<-> numpy conversions, the topic names, the arm's geometry.

Importing it (every dkmpc package does, first) pins numpy's and torch's CPU kernels: cpu_kernels.py."""
from . import cpu_kernels

# before numpy or torch loads: one floating-point path on every x86-64 CPU (cpu_kernels.py)
cpu_kernels.pin()
