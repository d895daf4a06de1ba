"""The static solver's damped Newton iteration, compiled beside the force kernel.

The same iteration as ``equilibrium._iterate`` describes, run in one compiled call: the
residual and its exact Jacobian (``stiffness.static_stiffness``), the symmetrised Newton step, the Levenberg-Marquardt retry of a step
that raised the weighted residual, and the step limit, with no Python between
iterations (which cost more than the kernel itself did).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .forces import unflatten
from .stiffness import static_stiffness

CONVERGED, STALLED, OUT_OF_RANGE = 0, 1, 2
NEWTON_DAMPING = 1e-6  # of each diagonal stiffness: a near-singular knee moves least


@njit(cache=True)
def _newton_step(jacobian, r):
    stiffness = -0.5 * (jacobian + jacobian.T)
    for i in range(r.shape[0]):
        stiffness[i, i] += NEWTON_DAMPING * max(abs(stiffness[i, i]), 1e-9)
    return np.linalg.solve(stiffness, r)


@njit(cache=True)
def _marquardt_step(jacobian, r, weight, damping):
    """The step minimising |W (r + J dx)|^2 + damping |D dx|^2, D the scale of W J."""
    n = r.shape[0]
    wj = np.empty_like(jacobian)
    for i in range(n):
        wj[i] = weight[i] * jacobian[i]
    normal = wj.T @ wj
    largest = 0.0
    for i in range(n):
        largest = max(largest, normal[i, i])
    for i in range(n):
        normal[i, i] += damping * max(normal[i, i], 1e-12 * largest + 1e-300)
    return -np.linalg.solve(normal, wj.T @ (weight * r))


@njit(cache=True)
def iterate(q0, free, weight, tolerance, max_step, max_iter, lower, upper, point, direction, magnitude, scratch, outputs,
            *inputs):
    """Returns (status, pose, merit): CONVERGED with the equilibrium, OUT_OF_RANGE with one
    beyond the joint's range (``lower``, ``upper``), or STALLED with the best pose reached.
    ``scratch`` and ``outputs`` are a ``stiffness.StiffnessWorkspace``'s, ``inputs`` the
    model's flattened ``forces.KernelInputs``."""
    k = unflatten(inputs)
    n = free.shape[0]
    tau, full_jacobian = outputs[0], outputs[1]
    pose = q0.copy()
    best_merit, best_pose = np.inf, pose.copy()
    best_r, best_jacobian = np.zeros(n), np.zeros((n, n))
    r, jacobian = np.zeros(n), np.zeros((n, n))
    damping = 0.0
    for _ in range(max_iter):
        static_stiffness(pose, True, point, direction, magnitude, *scratch, *outputs, k)
        for a in range(n):
            r[a] = tau[free[a]]
        merit = np.sum((r * weight) ** 2)
        if merit > best_merit:  # the last step made things worse: retry it damped
            pose, r, jacobian = best_pose.copy(), best_r.copy(), best_jacobian.copy()
            damping = max(damping * 10.0, 1e-6)
            if damping > 1e8:
                break
        else:
            if np.all(np.abs(r) < tolerance):
                inside = np.all(pose >= lower) and np.all(pose <= upper)
                return (CONVERGED if inside else OUT_OF_RANGE), pose, merit
            for a in range(n):
                for b in range(n):
                    jacobian[a, b] = full_jacobian[free[a], free[b]]
            best_merit, best_pose, best_r, best_jacobian = merit, pose.copy(), r.copy(), jacobian.copy()
            damping = damping / 3.0 if damping > 1e-6 else 0.0
        try:
            dx = _newton_step(jacobian, r) if damping == 0.0 else _marquardt_step(jacobian, r, weight, damping)
        except Exception:  # noqa: BLE001 - numba catches no narrower class: a singular matrix
            damping = max(damping * 10.0, 1e-6)
            continue
        scale = 1.0
        for a in range(n):
            if abs(dx[a]) * scale > max_step[a]:
                scale = max_step[a] / abs(dx[a])
        pose = pose.copy()
        for a in range(n):
            pose[free[a]] += scale * dx[a]
    return STALLED, best_pose, best_merit
