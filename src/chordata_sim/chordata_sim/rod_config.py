"""The ``rod`` section of SimConfig: what the Cosserat-rod plant needs beyond the shared sections.

The rod plant (rod_plant.py) takes the arm's lengths, masses, platforms, bending stiffness, bellows,
gravity, payload and damping ratio from ``arm``, and ``pneumatics`` and ``tracker`` unchanged; this
section holds only what a rod has and the PCC model has not: its discretisation, the stiffnesses
of the modes the PCC model leaves out (stretch, shear, twist) and where the damping is anchored.
The PCC plant ignores it.
"""
from __future__ import annotations

from dataclasses import dataclass

from dkmpc_common.settings import param

N_SEGMENTS = 3


@dataclass
class RodConfig:
    """The Cosserat rod of plant 'rod' (PyElastica): numerics and the modes the PCC model has not."""
    elements_per_segment: list = param(
        [11, 10, 9], 'rod elements per segment, base to tip (about 15 mm each); more elements need '
        'a smaller time step', lo=2, hi=100, length=N_SEGMENTS, estimate=False)
    time_step_s: float = param(
        2.5e-4, 'explicit time step of the rod (position Verlet); it must divide the tracker period '
        'and stay below the element wave-crossing time (about 4e-4 s with the defaults)',
        lo=1e-6, hi=1e-3, unit='s', estimate=False)
    axial_stiffness_n: float = param(
        2000.0, 'EA of the spine: it is nearly inextensible; low enough to keep the time step '
        'large (the rest lengths are shortened so that the hanging rod is 450 mm long)',
        lo=10.0, hi=1e6, unit='N', estimate=True)
    shear_stiffness_n: float = param(
        2000.0, 'GA of the section (shear along the bellows); large against the bending loads',
        lo=10.0, hi=1e6, unit='N', estimate=True)
    torsion_ratio: float = param(
        0.667, 'torsional over bending stiffness GJ / EI of each segment (0.667: an isotropic '
        'section with Poisson ratio 0.5)', lo=0.01, hi=100.0, estimate=True)
    damping_anchor_hz: list = param(
        [1.98, 6.4], 'anchors of the Rayleigh damping (mass- plus bending-stiffness-proportional): '
        'nominally arm.damping_ratio at these two frequencies; chosen so that the rod\'s first two '
        'bending modes (1.77 and 7.1 Hz) get arm.damping_ratio as measured (gravity\'s share of '
        'the stiffness is not damped), the third (16 Hz) about twice that', lo=0.01, hi=1000.0,
        unit='Hz', length=2, estimate=False)
