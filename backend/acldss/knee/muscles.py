"""Hill-type muscles with a rigid tendon and Thelen (2003) force-length curves.

Rigid tendon: the fibre takes all length change of the musculotendon unit beyond the
tendon slack length, with constant-thickness pennation.  Force-velocity is left out so
that the quasi-static and dynamic solvers balance the same forces; the muscles here
only hold tone (activation 0.014-0.02 in the model files), so the velocity term would be small.
Curves: Thelen 2003, J Biomech Eng 125:70 (KshapeActive 0.45, KshapePassive 4,
FmaxMuscleStrain 0.6), as in OpenSim's Thelen2003Muscle.  The force laws are numba ufuncs,
shared by numpy callers and the compiled force kernel.
"""

from __future__ import annotations

import numpy as np
from numba import vectorize
from scipy.special import erf

GAMMA = 0.45
K_PE = 4.0
STRAIN_PE = 0.6


@vectorize(["float64(float64, float64, float64, float64)"], cache=True)
def fiber_length(mt_length, slack, opt, pennation):
    """Fibre length for a musculotendon length (rigid tendon, constant-thickness pennation)."""
    height = opt * np.sin(pennation)
    along = max(mt_length - slack, 0.0)
    return np.sqrt(along * along + height * height)


@vectorize(["float64(float64)"], cache=True)
def active_force_length(norm_len):
    return np.exp(-((norm_len - 1.0) ** 2) / GAMMA)


@vectorize(["float64(float64)"], cache=True)
def passive_force_length(norm_len):
    return np.expm1(K_PE * max(norm_len - 1.0, 0.0) / STRAIN_PE) / np.expm1(K_PE)


@vectorize(["float64(float64, float64, float64, float64, float64, float64)"], cache=True)
def tendon_force(mt_length, fmax, opt, slack, pennation, activation):
    fiber = fiber_length(mt_length, slack, opt, pennation)
    n = fiber / opt
    cos_p = max(mt_length - slack, 0.0) / fiber
    return fmax * (activation * active_force_length(n) + passive_force_length(n)) * cos_p


@vectorize(["float64(float64, float64, float64, float64, float64, float64)"], cache=True)
def tendon_stiffness(mt_length, fmax, opt, slack, pennation, activation):
    """d(tendon_force)/d(mt_length) (N/m), for the analytic Jacobian; zero while slack."""
    along = mt_length - slack
    if along <= 0.0:
        return 0.0
    height = opt * np.sin(pennation)
    fiber = np.sqrt(along * along + height * height)
    n, cos_p = fiber / opt, along / fiber
    active = activation * active_force_length(n)
    passive = passive_force_length(n)
    slope = -2.0 * (n - 1.0) / GAMMA * active
    if n > 1.0:
        slope += K_PE / STRAIN_PE * np.exp(K_PE * (n - 1.0) / STRAIN_PE) / np.expm1(K_PE)
    return fmax * (slope * cos_p * cos_p / opt + (active + passive) * height * height / fiber ** 3)


def elastic_energy(mt_length, fmax, opt, slack, pennation, activation):
    """Work done on the unit from the fibre's shortest length (J); with a rigid tendon the
    tendon force times d(mt length) equals the fibre force times d(fibre length)."""
    fiber = fiber_length(mt_length, slack, opt, pennation)
    n = fiber / opt
    g = np.sqrt(GAMMA)
    active = 0.5 * np.sqrt(np.pi) * g * erf((n - 1.0) / g)
    stretch = np.maximum(n - 1.0, 0.0)
    passive = ((STRAIN_PE / K_PE) * np.expm1(K_PE * stretch / STRAIN_PE) - stretch) / np.expm1(K_PE)
    return fmax * opt * (activation * active + passive)
