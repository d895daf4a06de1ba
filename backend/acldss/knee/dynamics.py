"""Forward dynamics: Pinocchio's articulated-body algorithm and a stiff implicit integrator.

The tibia hangs from the fixed femur on a chain of six 1-DoF joints in the order of
``kinematics.COORDINATES`` (three prismatic along the femur's axes, then revolute about
-z, x, y); only the last body carries mass.  Gravity is Pinocchio's; every other force
comes from the force kernel (``forces.Workspace``).  Prescribed coordinates (flexion held during a Lachman
test) are frozen into the chain's joint placements, so the integrated state holds only the
free coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp

from .errors import ConvergenceError
from .forces import ExternalLoad, Workspace
from .kinematics import COORDINATES, ROTATION_AXES
from .model import KneeModel


def _joint(i: int):
    return [pin.JointModelPX, pin.JointModelPY, pin.JointModelPZ,
            lambda: pin.JointModelRevoluteUnaligned(*ROTATION_AXES[0]), pin.JointModelRX, pin.JointModelRY][i]()


def _held_placement(i: int, value: float) -> pin.SE3:
    """The rigid transform a held coordinate stands for."""
    if i < 3:
        offset = np.zeros(3)
        offset[i] = value
        return pin.SE3(np.eye(3), offset)
    return pin.SE3(pin.AngleAxis(value, np.array(ROTATION_AXES[i - 3])).matrix(), np.zeros(3))


def build_pinocchio(model: KneeModel, held: dict[int, float] | None = None) -> pin.Model:
    """The joint chain with the ``held`` coordinates (index -> value) frozen into the
    placements of the joints that follow them."""
    held = held or {}
    pm = pin.Model()
    pm.name = "knee"
    parent, placement = 0, pin.SE3.Identity()
    free = [i for i in range(6) if i not in held]
    for i, name in enumerate(COORDINATES):
        if i in held:
            placement = placement * _held_placement(i, held[i])
            continue
        parent = pm.addJoint(parent, _joint(i), placement, name)
        placement = pin.SE3.Identity()
    pm.appendBodyToJoint(parent, pin.Inertia(model.tibia_mass, model.tibia_com, model.tibia_inertia), placement)
    pm.lowerPositionLimit, pm.upperPositionLimit = model.lower[free].copy(), model.upper[free].copy()
    pm.damping = model.damping[free].copy()
    pm.gravity = pin.Motion(model.gravity, np.zeros(3))
    return pm


@dataclass
class ForwardSimulation:
    """A knee with some coordinates held at values; integrates the others."""

    model: KneeModel
    held: dict[int, float]  # coordinate index -> value (rad or m)
    rtol: float = 1e-3  # 0.1 % of a reading: 5 um at 5 mm, far below an arthrometer's 0.3 mm noise
    atol: float = 1e-7  # m, rad, m/s, rad/s: 0.1 um on positions

    def __post_init__(self):
        self.free = [i for i in range(6) if i not in self.held]
        q_ref = np.zeros(6)
        for i, value in self.held.items():
            q_ref[i] = value
        self.pin_model = build_pinocchio(self.model, self.held)
        self.pin_data = self.pin_model.createData()
        self._q = q_ref
        self._one = Workspace(self.model, 1)
        self._batch = Workspace(self.model, 2 * len(self.free) + 1)
        for ws in (self._one, self._batch):
            ws.q[:] = q_ref
        self.evaluations = 0

    def full_state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.free)
        q, v = self._q.copy(), np.zeros(6)
        q[self.free], v[self.free] = x[:n], x[n:]
        return q, v

    def generalized_forces(self, x: np.ndarray, load: ExternalLoad | None) -> np.ndarray:
        n = len(self.free)
        ws = self._one
        ws.q[0, self.free], ws.v[0, self.free] = x[:n], x[n:]
        self.evaluations += 1
        return ws.evaluate(True, load, gravity=False)[0, self.free]

    def acceleration(self, x: np.ndarray, load: ExternalLoad | None) -> np.ndarray:
        n = len(self.free)
        tau = self.generalized_forces(x, load)
        return pin.aba(self.pin_model, self.pin_data, x[:n], x[n:], tau)

    def _jacobian(self, x: np.ndarray, load: ExternalLoad | None) -> np.ndarray:
        """d(x')/dx: Pinocchio's ABA derivatives plus M^-1 times the batched finite-difference
        derivative of the applied forces."""
        n = len(self.free)
        h = 1e-7
        ws = self._batch
        ws.q[:, self.free], ws.v[:, self.free] = x[:n], x[n:]
        steps = np.arange(n)
        ws.q[1 + steps, np.array(self.free)] += h
        ws.v[1 + n + steps, np.array(self.free)] += h
        tau = ws.evaluate(True, load, gravity=False)[:, self.free]
        self.evaluations += 1
        dtau = (tau[1:] - tau[0]).T / h  # (n, 2n)
        pin.computeABADerivatives(self.pin_model, self.pin_data, x[:n], x[n:], tau[0])
        minv = np.triu(self.pin_data.Minv) + np.triu(self.pin_data.Minv, 1).T
        jac = np.zeros((2 * n, 2 * n))
        jac[:n, n:] = np.eye(n)
        jac[n:, :n] = self.pin_data.ddq_dq + minv @ dtau[:, :n]
        jac[n:, n:] = self.pin_data.ddq_dv + minv @ dtau[:, n:]
        return jac

    def run(self, x0: np.ndarray, duration: float, load_at=None, method: str = "BDF"):
        """Integrate for ``duration`` seconds; ``load_at(t)`` gives the external load or None.
        Returns the final state; raises ConvergenceError if the integrator fails."""
        n = len(self.free)

        def rhs(t, x):
            load = load_at(t) if load_at else None
            return np.concatenate([x[n:], self.acceleration(x, load)])

        def jac(t, x):
            return self._jacobian(x, load_at(t) if load_at else None)

        implicit = {"jac": jac} if method in ("Radau", "BDF", "LSODA") else {}
        sol = solve_ivp(rhs, (0.0, duration), x0, method=method, rtol=self.rtol, atol=self.atol, **implicit)
        if not sol.success or not np.all(np.isfinite(sol.y[:, -1])):
            raise ConvergenceError(f"forward simulation failed: {sol.message}")
        q, _ = self.full_state(sol.y[:, -1])
        if np.any(q < self.model.lower) or np.any(q > self.model.upper):
            raise ConvergenceError("forward simulation left the joint's range")
        return sol.y[:, -1]
