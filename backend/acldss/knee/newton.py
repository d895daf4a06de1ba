"""The static solver's damped Newton iteration, compiled beside the force kernel.

The same iteration as ``equilibrium._iterate`` describes, run in one compiled call: the
residual and its forward-difference Jacobian (one batch of n + 1 poses through
``forces._forces``), the symmetrised Newton step, the Levenberg-Marquardt retry of a step
that raised the weighted residual, and the step limit, with no Python between
iterations (which cost more than the kernel itself did).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .forces import _forces

CONVERGED, STALLED = 0, 1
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
def iterate(q0, free, weight, tolerance, max_step, fd_step, max_iter, point, direction, n_bundles,
            q, v, magnitude, scratch, outputs, arrays):
    """Returns (status, pose, merit): CONVERGED with the equilibrium, or STALLED with the
    best pose reached.  ``q``, ``v``, ``magnitude``, ``scratch`` and ``outputs`` are a
    ``forces.Workspace`` of n + 1 poses (the load's magnitude already set), ``arrays`` the
    model's kernel arrays."""
    n = free.shape[0]
    tau = outputs[0]
    pose = q0.copy()
    best_merit, best_pose = np.inf, pose.copy()
    best_r, best_jacobian = np.zeros(n), np.zeros((n, n))
    r, jacobian = np.zeros(n), np.zeros((n, n))
    damping = 0.0
    for _ in range(max_iter):
        for k in range(n + 1):
            q[k] = pose
        for k in range(n):
            q[k + 1, free[k]] += fd_step
        _forces(q, v, False, True, False, point, direction, magnitude, n_bundles, *scratch, *outputs, *arrays)
        for a in range(n):
            r[a] = tau[0, free[a]]
        merit = np.sum((r * weight) ** 2)
        if merit > best_merit:  # the last step made things worse: retry it damped
            pose, r, jacobian = best_pose.copy(), best_r.copy(), best_jacobian.copy()
            damping = max(damping * 10.0, 1e-6)
            if damping > 1e8:
                break
        else:
            if np.all(np.abs(r) < tolerance):
                return CONVERGED, pose, merit
            for a in range(n):
                for b in range(n):
                    jacobian[a, b] = (tau[b + 1, free[a]] - r[a]) / fd_step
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
