"""Quasi-static equilibrium of the free coordinates (damped Newton, batched Jacobian).

Determinacy: where no ligament is taut (an ACL-deficient knee near zero anterior load)
the knee is still held by muscle tone (activation 0.02 by default), which presses the
condyles into the dished medial plateau (and by gravity, where the model has it).  Where
the stiffness is still near-singular, the Levenberg-Marquardt damping makes each solve move the least from its
starting pose (the previous load level or flexion angle), so a load sweep follows the
continuous branch a forward simulation follows.
"""

from __future__ import annotations

import numpy as np

from .forces import ExternalLoad, Workspace
from .kinematics import COORDINATES, FLEXION, tibia_pose
from .model import KneeModel

FREE_BUT_FLEXION = (0, 1, 2, 4, 5)
FORCE_TOL_N = 1e-3
MOMENT_TOL_NM = 2e-5
LEVER_M = 0.02  # weighs moments against forces in the merit function
FD_STEP = 1e-7
MAX_STEP = np.array([2e-3, 2e-3, 2e-3, 0.05, 0.05, 0.05])  # m, rad


class ConvergenceError(RuntimeError):
    """A solver that did not reach a solution; nothing it computed is returned."""


def solve(model: KneeModel, q0, load: ExternalLoad | None = None, free=FREE_BUT_FLEXION,
          max_iter: int = 100) -> np.ndarray:
    """Configuration with zero generalised force on the ``free`` coordinates, from ``q0``."""
    free = list(free)
    n = len(free)
    is_translation = np.array(free) < 3
    weight = np.where(is_translation, 1.0, 1.0 / LEVER_M)
    tolerance = np.where(is_translation, FORCE_TOL_N, MOMENT_TOL_NM)
    q = np.array(q0, dtype=float)
    ws = Workspace(model, n + 1)
    mu = 1e-6
    merit, q_prev = None, q
    for _ in range(max_iter):
        ws.q[:] = q
        ws.q[np.arange(1, n + 1), free] += FD_STEP
        tau = ws.evaluate(False, load)[:, free]
        r = tau[0]
        m = float(np.sum((r * weight) ** 2))
        if merit is not None and m > merit:  # the last step made things worse: undo it
            q = q_prev
            mu = max(mu * 10.0, 1e-4)
            if mu > 1e8:
                break
            continue
        merit, q_prev = m, q
        if np.all(np.abs(r) < tolerance):
            if np.any(q < model.lower) or np.any(q > model.upper):
                bad = [COORDINATES[i] for i in range(6) if not model.lower[i] <= q[i] <= model.upper[i]]
                raise ConvergenceError(f"equilibrium lies outside the joint range of {bad}")
            return q
        stiffness = -(tau[1:] - r).T / FD_STEP
        stiffness = 0.5 * (stiffness + stiffness.T)
        diag = np.maximum(np.abs(np.diag(stiffness)), 1e-9)
        try:
            dx = np.linalg.solve(stiffness + mu * np.diag(diag), r)
        except np.linalg.LinAlgError:
            mu *= 10.0
            continue
        limit = MAX_STEP[free]
        dx *= min(1.0, float(np.min(limit / np.maximum(np.abs(dx), 1e-300))))
        q = q.copy()
        q[free] += dx
        mu = max(mu / 3.0, 1e-9)
    raise ConvergenceError(
        f"equilibrium not found in {max_iter} iterations (residual {np.sqrt(merit):.3g} N); "
        "the knee may have no stable pose under this load")


def follow_load(model: KneeModel, q_from, load_at, start: float, stop: float, min_step: float = 0.5,
                free=FREE_BUT_FLEXION) -> np.ndarray:
    """Equilibrium under ``load_at(stop)`` reached from the one under ``load_at(start)`` at
    ``q_from``: one step if it converges, else by halving the load increment (down to
    ``min_step``), so that a steep stretch of the load path is followed, not jumped."""
    try:
        return solve(model, q_from, load_at(stop), free)
    except ConvergenceError:
        if abs(stop - start) <= min_step:
            raise
    middle = 0.5 * (start + stop)
    q = follow_load(model, q_from, load_at, start, middle, min_step, free)
    return follow_load(model, q, load_at, middle, stop, min_step, free)


def follow_flexion(model: KneeModel, q_from, flexion: float) -> np.ndarray:
    """Guess for a new flexion angle: turn the tibia about the condyles' centre, so that the
    condyles keep their place on the plateau."""
    q = np.array(q_from, dtype=float)
    centre = model.contact.sphere_centers.mean(axis=0)
    old = tibia_pose(q)
    q[FLEXION] = flexion
    new = tibia_pose(q)
    in_tibia = old.R[0].T @ (centre - old.p[0])
    q[:3] = centre - new.R[0] @ in_tibia
    return q


def flex_to(model: KneeModel, q_from, start: float, stop: float, min_step: float = np.radians(0.1),
            load: ExternalLoad | None = None) -> np.ndarray:
    """Equilibrium at flexion ``stop`` (rad) reached from the one at ``start`` (``q_from``):
    one step if it converges, else by halving the flexion increment down to ``min_step``,
    so that a stretch where the pose changes fast (a graft or ligament going taut) is
    followed rather than jumped."""
    try:
        return solve(model, follow_flexion(model, q_from, stop), load)
    except ConvergenceError:
        if abs(stop - start) <= min_step:
            raise
    middle = 0.5 * (start + stop)
    q = flex_to(model, q_from, start, middle, min_step, load)
    return flex_to(model, q, middle, stop, min_step, load)


def unloaded_pose(model: KneeModel, flexion: float, max_step: float = np.radians(10.0)) -> np.ndarray:
    """Equilibrium without external load at ``flexion`` (rad), reached from full extension
    by continuation in flexion."""
    q = solve(model, np.zeros(6))
    steps = max(1, int(np.ceil(abs(flexion) / max_step)))
    angles = np.linspace(0.0, flexion, steps + 1)
    for start, stop in zip(angles[:-1], angles[1:], strict=True):
        q = flex_to(model, q, start, stop)
    return q
