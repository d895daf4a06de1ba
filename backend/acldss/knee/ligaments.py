"""Blankevoort et al. (1991) ligament law, dissertation eq. 3.1-3.3, with OpenSim's damping.

Vectorised over bundles; ``k`` is force per unit strain (N), ``eps_l`` half the transition
strain (eq. 3.1 uses 2 eps_l as the end of the toe region).  The damping term follows
OpenSim 4.5's ``Blankevoort1991Ligament``: ``c * strain_rate``, only while the bundle is
lengthening and taut, blended in linearly over the first 1 % of strain; the total is
clamped at zero.
"""

from __future__ import annotations

import numpy as np

EPS_L = 0.03
DAMPING_BLEND_STRAIN = 0.01


def zero_load_length(reference_length, reference_strain):
    """Eq. 3.3: l0 = l_r / (1 + eps_r)."""
    return reference_length / (1.0 + reference_strain)


def spring_force(strain, k, eps_l=EPS_L):
    """Eq. 3.1: zero when slack, quadratic toe up to 2 eps_l, then linear."""
    e = np.maximum(strain, 0.0)
    return np.where(e <= 2.0 * eps_l, (0.25 / eps_l) * k * e * e, k * (e - eps_l))


def damping_force(strain, strain_rate, c):
    blend = np.clip(strain / DAMPING_BLEND_STRAIN, 0.0, 1.0)
    return c * np.maximum(strain_rate, 0.0) * blend


def total_force(strain, strain_rate, k, c, eps_l=EPS_L):
    return np.maximum(spring_force(strain, k, eps_l) + damping_force(strain, strain_rate, c), 0.0)


def strain_energy(strain, k, l0, eps_l=EPS_L):
    """Integral of the spring force over length (J): the potential the static solver balances."""
    e = np.maximum(strain, 0.0)
    e_t = 2.0 * eps_l
    toe = k * np.minimum(e, e_t) ** 3 / (12.0 * eps_l)
    over = np.maximum(e - e_t, 0.0)
    linear = k * (over * (e_t - eps_l) + 0.5 * over * over)
    return l0 * (toe + linear)
