"""The static generalised forces and their exact Jacobian d(tau)/dq, in one compiled call.

The static solver's Newton step needs the knee's stiffness at each iterate.  A forward
difference costs six more force evaluations and carries the step's truncation error;
here it comes from the same geometry at the cost of about one: every element's force is
-t(L) dL/dq (its tension along its length's gradient), so its Jacobian is
-t'(L) g g^T - t d2L/dq2 with the length Hessian from the paths; contact's, gravity's
and the load's come from the tibia's point Jacobians and the rotation's second
derivatives (``kinematics.rotation_derivatives``).  Damping and velocity terms are not
here: the static solver has none.
"""

from __future__ import annotations

import threading

import numpy as np
from numba import njit

from .contact import contact_stiffness
from .forces import ExternalLoad, kernel_inputs, unflatten
from .kinematics import FLEXION, add_point_curvature, frame, point_jacobian, rotation_derivatives
from .ligaments import EPS_L, spring_force, spring_stiffness
from .model import KneeModel
from .muscles import tendon_force, tendon_stiffness
from .paths import patella_curvature, path_geometry, path_scratch, path_stiffness


class StiffnessWorkspace:
    """Scratch for ``static_stiffness`` on one pose of one model: ``tau`` (6,) and ``jac``
    (6,6) (N or N m per m or rad; ``jac[i, j] = d tau_i / d q_j``), the elements' lengths
    and tensions (E,), and their length gradients (E,6; a slack element's row zero)."""

    def __init__(self, model: KneeModel):
        n_elements = model.paths.n_elements
        self.model = model
        self.tau, self.jac = np.empty(6), np.empty((6, 6))
        self.lengths, self.tensions = np.empty(n_elements), np.empty(n_elements)
        self.gradient = np.empty((n_elements, 6))
        self.scratch = path_scratch(model.paths)
        self.inputs = kernel_inputs(model)

    @classmethod
    def of(cls, model: KneeModel) -> StiffnessWorkspace:
        """This thread's workspace for ``model``, made once: a solve is some ten microseconds
        of kernel, and making the arrays afresh each time cost half as much again.  One per
        thread, so that threads sharing a model never share scratch."""
        workspaces = model.__dict__.setdefault("_stiffness_workspaces", {})
        thread = threading.get_ident()
        if thread not in workspaces:
            workspaces[thread] = cls(model)
        return workspaces[thread]

    @property
    def outputs(self) -> tuple:
        """What ``static_stiffness`` writes, in its argument order (after the scratch)."""
        return self.tau, self.jac, self.lengths, self.tensions, self.gradient

    @staticmethod
    def load_arguments(load: ExternalLoad | None) -> tuple[np.ndarray, np.ndarray, float]:
        """The load as the kernel takes it: point, direction, magnitude."""
        if load is None:
            return _NOWHERE, _NOWHERE, 0.0
        return load.point, load.direction, float(load.magnitude_n)

    def evaluate(self, q: np.ndarray, load: ExternalLoad | None = None, gravity: bool = True):
        """(tau, jac) at the configuration ``q``; both arrays are overwritten by the next call."""
        point, direction, magnitude = self.load_arguments(load)
        _stiffness_entry(np.asarray(q, dtype=float), gravity, point, direction, magnitude, *self.scratch,
                         *self.outputs, *self.inputs)
        return self.tau, self.jac


_NOWHERE = np.zeros((1, 3))


@njit(cache=True)
def _stiffness_entry(q, gravity, load_point, load_direction, load_magnitude, x, vel, unit, rates, tau, jac, lengths,
                     tensions, gradient, *inputs):
    static_stiffness(q, gravity, load_point, load_direction, load_magnitude, x, vel, unit, rates, tau, jac, lengths,
                     tensions, gradient, unflatten(inputs))


@njit(cache=True)
def static_stiffness(q, gravity, load_point, load_direction, load_magnitude, x, vel, unit, rates, tau, jac, lengths,
                     tensions, gradient, k):
    """Fill ``tau`` with the static generalised forces at ``q`` (those ``forces._forces``
    gives without rates) and ``jac`` with their derivative; ``k``: the model's ``KernelInputs``."""
    n_bundles, zero_load_length, stiffness = k.n_bundles, k.zero_load_length, k.stiffness
    fmax, opt, slack, pennation, activation = k.fmax, k.optimal_length, k.slack_length, k.pennation, k.activation
    R, axes = np.empty((3, 3)), np.empty((3, 3))
    dR, d2R = np.empty((3, 3, 3)), np.empty((3, 3, 3, 3))
    frame(q, R, axes)
    rotation_derivatives(q, dR, d2R)
    p = q[:3]
    still = np.zeros(3)
    dpos = path_geometry(R, p, still, still, False, q[FLEXION], 0.0, k.paths, lengths, rates, x, vel, unit)
    d2pos = np.empty(3)
    patella_curvature(q[FLEXION], k.paths.pat_radius, k.paths.pat_angle0, k.paths.pat_ratio, d2pos)
    slope = np.empty(lengths.shape[0])  # dt/dL, N/m
    for e in range(n_bundles):
        strain = lengths[e] / zero_load_length[e] - 1.0
        tensions[e] = spring_force(strain, stiffness[e], EPS_L)
        slope[e] = spring_stiffness(strain, stiffness[e], EPS_L) / zero_load_length[e]
    for j in range(fmax.shape[0]):
        e = n_bundles + j
        tensions[e] = tendon_force(lengths[e], fmax[j], opt[j], slack[j], pennation[j], activation[j])
        slope[e] = tendon_stiffness(lengths[e], fmax[j], opt[j], slack[j], pennation[j], activation[j])
    tau[:] = 0.0
    jac[:] = 0.0
    path_stiffness(dR, d2R, dpos, d2pos, k.paths, x, unit, tensions, slope, gradient, jac)
    for e in range(lengths.shape[0]):
        for a in range(6):
            tau[a] -= tensions[e] * gradient[e, a]
            for b in range(6):
                jac[a, b] -= slope[e] * gradient[e, a] * gradient[e, b]
    contact_stiffness(R, p, dR, d2R, k.contact, tau, jac)
    J, F = np.empty((3, 6)), np.empty(3)
    if gravity:  # tau = (dx/dq)^T m g at the centre of mass; its Jacobian m g . d2x/dq2
        for r in range(3):
            F[r] = k.tibia_mass * k.gravity[r]
        _add_point_force(dR, d2R, k.tibia_com, F, J, tau, jac)
    if load_magnitude != 0.0:  # follower forces: F = magnitude R d also turns with the tibia
        for f in range(load_point.shape[0]):
            d = load_direction[f]
            for r in range(3):
                F[r] = load_magnitude * (R[r, 0] * d[0] + R[r, 1] * d[1] + R[r, 2] * d[2])
            _add_point_force(dR, d2R, load_point[f], F, J, tau, jac)
            for j in range(3):
                for r in range(3):
                    dF = load_magnitude * (dR[j, r, 0] * d[0] + dR[j, r, 1] * d[1] + dR[j, r, 2] * d[2])
                    for a in range(6):
                        jac[a, 3 + j] += J[r, a] * dF


@njit(cache=True)
def _add_point_force(dR, d2R, point, F, J, tau, jac):
    """Add a force F (femur frame, fixed) at a tibial point: (dx/dq)^T F to tau, F . d2x/dq2
    to jac; leaves the point's Jacobian in J."""
    point_jacobian(dR, point, J)
    for a in range(6):
        tau[a] += J[0, a] * F[0] + J[1, a] * F[1] + J[2, a] * F[2]
    add_point_curvature(d2R, point, F, 1.0, jac)
