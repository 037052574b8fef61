"""Deep Koopman and RBF Koopman models of the arm: data collection, training from bags, scoring, the encoder service."""
import dkmpc_common  # noqa: F401  (first: it pins the CPU kernels before numpy loads, dkmpc_common.cpu_kernels)
