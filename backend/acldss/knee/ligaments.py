"""Blankevoort et al. (1991) ligament law, dissertation eq. 3.1-3.3, with OpenSim's damping.

``k`` is force per unit strain (N), ``eps_l`` half the transition strain (eq. 3.1 uses
2 eps_l as the end of the toe region).  The damping term follows OpenSim 4.5's
``Blankevoort1991Ligament``: ``c * strain_rate``, only while the bundle is lengthening and
taut, blended in over the first 1 % of strain by Simbody's quintic ``stepUp``
(10x^3 - 15x^4 + 6x^5, found against OpenSim itself: the shared CSV samples the blend only
at x = 0.5, where a linear blend agrees too); the total is clamped at zero.

The force laws are numba ufuncs: numpy calls them on arrays, and the compiled force
kernel (``forces.py``) calls the same functions on scalars.
"""

from __future__ import annotations

import numpy as np
from numba import vectorize

EPS_L = 0.03
DAMPING_BLEND_STRAIN = 0.01


def zero_load_length(reference_length, reference_strain):
    """Eq. 3.3: l0 = l_r / (1 + eps_r)."""
    return reference_length / (1.0 + reference_strain)


@vectorize(["float64(float64, float64, float64)"], cache=True)
def spring_force(strain, k, eps_l):
    """Eq. 3.1: zero when slack, quadratic toe up to 2 eps_l, then linear."""
    if strain <= 0.0:
        return 0.0
    if strain <= 2.0 * eps_l:
        return 0.25 * k * strain * strain / eps_l
    return k * (strain - eps_l)


@vectorize(["float64(float64, float64, float64)"], cache=True)
def spring_stiffness(strain, k, eps_l):
    """d(spring_force)/d(strain), for the analytic Jacobian (``knee/stiffness.py``)."""
    if strain <= 0.0:
        return 0.0
    if strain <= 2.0 * eps_l:
        return 0.5 * k * strain / eps_l
    return k


@vectorize(["float64(float64, float64, float64)"], cache=True)
def damping_force(strain, strain_rate, c):
    if strain <= 0.0 or strain_rate <= 0.0:
        return 0.0
    x = min(strain / DAMPING_BLEND_STRAIN, 1.0)
    return c * strain_rate * x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)


@vectorize(["float64(float64, float64, float64, float64, float64)"], cache=True)
def total_force(strain, strain_rate, k, c, eps_l):
    return max(spring_force(strain, k, eps_l) + damping_force(strain, strain_rate, c), 0.0)


def strain_energy(strain, k, l0, eps_l=EPS_L):
    """Integral of the spring force over length (J): the potential the static solver balances."""
    e = np.maximum(strain, 0.0)
    e_t = 2.0 * eps_l
    toe = k * np.minimum(e, e_t) ** 3 / (12.0 * eps_l)
    over = np.maximum(e - e_t, 0.0)
    linear = k * (over * (e_t - eps_l) + 0.5 * over * over)
    return l0 * (toe + linear)
