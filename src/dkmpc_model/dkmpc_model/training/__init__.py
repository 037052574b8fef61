"""Training: the pipeline from bags to a model file, the deep and RBF fits, scoring.

Importing it pins torch's CPU kernels to one path (numerics.py) before torch is loaded."""
from .numerics import pin_before_torch

pin_before_torch()
