"""The forward dynamics compiled beside the force kernel: the tibia's equations of motion
and an L-stable implicit integrator with error control, in one call per run.

Equations of motion.  One rigid body on the six-coordinate chain: with the Jacobians of
its centre of mass (Jc) and of its angular velocity (Jw, columns vee(dR/dq_j R^T)), the
mass matrix is M = m Jc^T Jc + Jw^T Iw Jw and the velocity terms are
b = m Jc^T (dJc/dt v) + Jw^T (Iw (dJw/dt v) + w x Iw w), both from the rotation's second
derivatives (``kinematics.rotation_derivatives``); held coordinates drop out with their
rows.  Gravity is in the force kernel.  ``tests/test_dynamics.py`` checks M and b against
Pinocchio's CRBA and RNEA.

Integrator.  Alexander's two-stage, stiffly accurate SDIRK (order 2, L-stable,
gamma = 1 - 1/sqrt 2), whose stages share one iteration matrix I - h gamma J.  The error is
estimated against the first-order solution y + h k1 and filtered through that matrix
(Shampine's device: the stiff components, which the method damps, do not shrink the
step).  Each stage is solved by simplified Newton with the Jacobian of the last good
step: its position block from the analytic stiffness (``stiffness.static_stiffness``), its
velocity block by differences in the rates (damping), refreshed when Newton slows.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .forces import _forces, unflatten
from .kinematics import frame, point_jacobian, rotation_derivatives
from .stiffness import static_stiffness

GAMMA = 1.0 - 1.0 / np.sqrt(2.0)
NEWTON_TOL = 0.05  # of the error tolerance: a stage solved well below what the step may err
MAX_NEWTON = 8
SAFETY, MAX_GROWTH, MAX_SHRINK = 0.9, 4.0, 0.2
SUCCEEDED, TOO_MANY_STEPS, STEP_TOO_SMALL = 0, 1, 2


@njit(cache=True)
def _vee_skew(a, out):
    """The axial vector of a's skew-symmetric part."""
    out[0] = 0.5 * (a[2, 1] - a[1, 2])
    out[1] = 0.5 * (a[0, 2] - a[2, 0])
    out[2] = 0.5 * (a[1, 0] - a[0, 1])


@njit(cache=True)
def mass_and_bias(q, v, mass, com, inertia, M, bias):
    """Fill the 6x6 mass matrix M(q) and the velocity terms b(q, v) of M a + b = tau."""
    R, axes = np.empty((3, 3)), np.empty((3, 3))
    dR, d2R = np.empty((3, 3, 3)), np.empty((3, 3, 3, 3))
    frame(q, R, axes)
    rotation_derivatives(q, dR, d2R)
    jc, jw = np.empty((3, 6)), np.zeros((3, 6))
    point_jacobian(dR, com, jc)
    column = np.empty(3)
    for j in range(3):
        _vee_skew(dR[j] @ R.T, column)
        jw[:, 3 + j] = column
    curve = np.zeros((3, 3))  # sum_jk d2R_jk v_j v_k: R's acceleration at zero coordinate acceleration
    for j in range(3):
        for k in range(3):
            curve += d2R[j, k] * (v[3 + j] * v[3 + k])
    bc, bw = curve @ com, np.empty(3)
    _vee_skew(curve @ R.T, bw)
    iw = R @ inertia @ R.T
    w = jw @ v
    spin = iw @ bw + np.cross(w, iw @ w)
    M[:] = mass * (jc.T @ jc) + jw.T @ iw @ jw
    bias[:] = mass * (jc.T @ bc) + jw.T @ spin


@njit(cache=True)
def derivative(t, x, duration, free, q_ref, point, direction, magnitude0, magnitude1, q, v, magnitude, scratch,
               outputs, k, out):
    """x' = (v, a) of the free coordinates at time t of a run whose load's magnitude goes
    linearly from ``magnitude0`` to ``magnitude1`` over ``duration``."""
    n = free.shape[0]
    q[0] = q_ref
    v[0] = 0.0
    for i in range(n):
        q[0, free[i]], v[0, free[i]] = x[i], x[n + i]
    magnitude[0] = magnitude0 + (magnitude1 - magnitude0) * min(t / duration, 1.0) if duration > 0.0 else magnitude1
    _forces(q, v, True, True, False, point, direction, magnitude, *scratch, *outputs, k)
    tau = outputs[0][0]
    M, bias = np.empty((6, 6)), np.empty(6)
    mass_and_bias(q[0], v[0], k.tibia_mass, k.tibia_com, k.tibia_inertia, M, bias)
    mf, rf = np.empty((n, n)), np.empty(n)
    for i in range(n):
        rf[i] = tau[free[i]] - bias[free[i]]
        for j in range(n):
            mf[i, j] = M[free[i], free[j]]
    a = np.linalg.solve(mf, rf)
    for i in range(n):
        out[i], out[n + i] = x[n + i], a[i]


@njit(cache=True)
def _jacobian(t, x, f0, duration, free, q_ref, point, direction, magnitude0, magnitude1, q, v, magnitude, scratch,
              outputs, k, stiff_scratch, stiff_outputs):
    """d(x')/dx, with x' itself into ``f0``: the position block M^-1 d(tau)/dq from the
    exact static stiffness (the damping's and the inertia's dependence on position left
    out: this matrix only steers Newton), the velocity block by forward differences in the
    rates.  Costs n + 2 force evaluations."""
    n = free.shape[0]
    derivative(t, x, duration, free, q_ref, point, direction, magnitude0, magnitude1, q, v, magnitude, scratch,
               outputs, k, f0)
    jac = np.zeros((2 * n, 2 * n))
    for i in range(n):
        jac[i, n + i] = 1.0
    qq = q_ref.copy()
    for i in range(n):
        qq[free[i]] = x[i]
    m = magnitude0 + (magnitude1 - magnitude0) * min(t / duration, 1.0) if duration > 0.0 else magnitude1
    static_stiffness(qq, True, point, direction, m, *stiff_scratch, *stiff_outputs, k)
    dtau = stiff_outputs[1]
    M, bias = np.empty((6, 6)), np.empty(6)
    mass_and_bias(qq, np.zeros(6), k.tibia_mass, k.tibia_com, k.tibia_inertia, M, bias)
    mf, kq = np.empty((n, n)), np.empty((n, n))
    for i in range(n):
        for j in range(n):
            mf[i, j] = M[free[i], free[j]]
            kq[i, j] = dtau[free[i], free[j]]
    block = np.linalg.solve(mf, kq)
    for i in range(n):
        for j in range(n):
            jac[n + i, j] = block[i, j]
    shifted, f1 = x.copy(), np.empty(2 * n)
    for j in range(n):
        h = 1e-6 * max(1.0, abs(x[n + j]))
        shifted[n + j] = x[n + j] + h
        derivative(t, shifted, duration, free, q_ref, point, direction, magnitude0, magnitude1, q, v, magnitude,
                   scratch, outputs, k, f1)
        shifted[n + j] = x[n + j]
        for i in range(n):
            jac[n + i, n + j] = (f1[n + i] - f0[n + i]) / h
    return jac


@njit(cache=True)
def _scaled_norm(e, y0, y1, rtol, atol):
    total = 0.0
    for i in range(e.shape[0]):
        scale = atol + rtol * max(abs(y0[i]), abs(y1[i]))
        total += (e[i] / scale) ** 2
    return np.sqrt(total / e.shape[0])


@njit(cache=True)
def derivative_entry(x, free, q_ref, point, direction, magnitude, q, v, magnitudes, scratch, outputs, out, *inputs):
    """x' under a constant load, called from Python with the inputs flat (``forces.kernel_inputs``)."""
    derivative(0.0, x, 0.0, free, q_ref, point, direction, magnitude, magnitude, q, v, magnitudes, scratch, outputs,
               unflatten(inputs), out)


@njit(cache=True)
def integrate(x0, duration, h0, rtol, atol, max_steps, free, q_ref, point, direction, magnitude0, magnitude1, q, v,
              magnitude, scratch, outputs, stiff_scratch, stiff_outputs, *inputs):
    """Returns (status, x at ``duration``, the last accepted step, force evaluations);
    ``inputs``: the model's flattened ``forces.KernelInputs``."""
    k = unflatten(inputs)
    m = x0.shape[0]
    y, t, h = x0.copy(), 0.0, min(h0, duration)
    f, k1, k2 = np.empty(m), np.empty(m), np.empty(m)
    jac = _jacobian(t, y, f, duration, free, q_ref, point, direction, magnitude0, magnitude1, q, v,
                                magnitude, scratch, outputs, k, stiff_scratch, stiff_outputs)
    evaluations = free.shape[0] + 2
    fresh = True
    last_h, theta = h, 0.5  # theta: Newton's last contraction rate
    have_slope = False  # k2 of the last step: the slope at y, for stage 1's predictor
    for _ in range(max_steps):
        if t >= duration:
            return SUCCEEDED, y, last_h, evaluations
        final = t + h >= duration * (1.0 - 1e-12)
        if final:
            h = duration - t
        iteration = -h * GAMMA * jac
        for i in range(m):
            iteration[i, i] += 1.0
        ok, slow = True, False
        stage, known = y.copy(), y.copy()  # stage 1: Y1 = y + h gamma f(t + gamma h, Y1)
        if have_slope:
            stage += h * GAMMA * k2
        for s in range(2):
            if s == 1:  # stage 2: Y2 = y + h (1 - gamma) k1 + h gamma f(t + h, Y2), from y + h k1
                for i in range(m):
                    known[i] = y[i] + h * (1.0 - GAMMA) * k1[i]
                    stage[i] = y[i] + h * k1[i]
            ts = t + (GAMMA * h if s == 0 else h)
            previous = np.inf
            converged = False
            for iteration_count in range(MAX_NEWTON):
                derivative(ts, stage, duration, free, q_ref, point, direction, magnitude0, magnitude1, q, v,
                           magnitude, scratch, outputs, k, f)
                evaluations += 1
                residual = known + h * GAMMA * f - stage
                delta = np.linalg.solve(iteration, residual)
                stage += delta
                size = _scaled_norm(delta, y, stage, rtol, atol)
                if not np.isfinite(size) or size > 2.0 * previous:
                    break
                if iteration_count > 0:
                    theta = size / previous
                # the error left after this update, if it keeps contracting at theta (Hairer & Wanner IV.8)
                if size <= NEWTON_TOL or (theta < 0.9 and theta / (1.0 - theta) * size <= NEWTON_TOL):
                    converged = True
                    slow = slow or iteration_count >= 3
                    break
                previous = size
            if not converged:
                ok = False
                break
            slope = k1 if s == 0 else k2
            for i in range(m):
                slope[i] = (stage[i] - known[i]) / (h * GAMMA)
        if not ok:  # Newton failed: a fresh Jacobian first, then a smaller step
            if not fresh:
                jac = _jacobian(t, y, f, duration, free, q_ref, point, direction, magnitude0, magnitude1, q, v,
                                magnitude, scratch, outputs, k, stiff_scratch, stiff_outputs)
                evaluations += free.shape[0] + 2
                fresh = True
            else:
                h *= 0.25
            have_slope = False
            if h < 1e-12 * max(duration, 1e-3):
                return STEP_TOO_SMALL, y, last_h, evaluations
            continue
        error = np.linalg.solve(iteration, h * GAMMA * (k2 - k1))
        size = _scaled_norm(error, y, stage, rtol, atol)
        factor = MAX_GROWTH if size == 0.0 else min(MAX_GROWTH, max(MAX_SHRINK, SAFETY / np.sqrt(size)))
        if size <= 1.0:
            t = duration if final else t + h
            y = stage.copy()
            have_slope = True
            last_h = h
            fresh = False
            if slow:  # Newton needed many iterations: the Jacobian has gone stale
                jac = _jacobian(t, y, f, duration, free, q_ref, point, direction, magnitude0, magnitude1, q, v,
                                magnitude, scratch, outputs, k, stiff_scratch, stiff_outputs)
                evaluations += free.shape[0] + 2
                fresh = True
        h *= factor
        if h < 1e-12 * max(duration, 1e-3):
            return STEP_TOO_SMALL, y, last_h, evaluations
    return (SUCCEEDED if t >= duration else TOO_MANY_STEPS), y, last_h, evaluations
