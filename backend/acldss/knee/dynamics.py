"""Forward dynamics of the tibia on the fixed femur, and the same chain for Pinocchio.

The tibia hangs from the femur on a chain of six 1-DoF joints in the order of
``kinematics.COORDINATES`` (three prismatic along the femur's axes, then revolute about
-z, x, y); only the last body carries mass.  ``ForwardSimulation`` integrates the free
coordinates (held ones, flexion in a Lachman test, stay at their values) with the
compiled equations of motion and integrator (``integrator.py``), whose per-step Python
overhead under scipy cost more than the physics.  ``build_pinocchio`` is the same chain
as a Pinocchio model: the reference the compiled mass matrix and velocity terms are
tested against, with held coordinates frozen into the joint placements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import integrator
from .errors import ConvergenceError
from .forces import ExternalLoad, Workspace
from .kinematics import COORDINATES, ROTATION_AXES
from .model import KneeModel
from .stiffness import StiffnessWorkspace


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
    """A knee with some coordinates held at values; integrates the others (compiled:
    ``integrator.integrate``)."""

    model: KneeModel
    held: dict[int, float]  # coordinate index -> value (rad or m)
    rtol: float = 1e-3  # 0.1 % of a reading: 5 um at 5 mm, far below an arthrometer's 0.3 mm noise
    atol: float = 1e-7  # m, rad, m/s, rad/s: 0.1 um on positions
    max_steps: int = 200_000

    def __post_init__(self):
        self.free = [i for i in range(6) if i not in self.held]
        self._free = np.array(self.free, dtype=np.int64)
        self._q = np.zeros(6)
        for i, value in self.held.items():
            self._q[i] = value
        self._one = Workspace(self.model, 1)
        self._stiffness = StiffnessWorkspace(self.model)
        self._step = 1e-4  # s: each run starts with the step the last one ended on
        self.evaluations = 0

    def full_state(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.free)
        q, v = self._q.copy(), np.zeros(6)
        q[self.free], v[self.free] = x[:n], x[n:]
        return q, v

    def _load_arguments(self, load: ExternalLoad | None, final_magnitude_n: float | None):
        point, direction, magnitude = StiffnessWorkspace.load_arguments(load)
        return point, direction, magnitude, magnitude if final_magnitude_n is None else float(final_magnitude_n)

    def derivative(self, x: np.ndarray, load: ExternalLoad | None = None) -> np.ndarray:
        """x' = (v, a) of the free coordinates under a constant ``load``."""
        ws, out = self._one, np.empty(len(x))
        point, direction, magnitude = StiffnessWorkspace.load_arguments(load)
        integrator.derivative_entry(np.asarray(x, dtype=float), self._free, self._q, point, direction, magnitude,
                                    ws.q, ws.v, ws.magnitude, ws.scratch, ws.kernel_outputs, out, *ws.inputs)
        return out

    def run(self, x0: np.ndarray, duration: float, load: ExternalLoad | None = None,
            final_magnitude_n: float | None = None) -> np.ndarray:
        """Integrate for ``duration`` seconds under ``load``, its magnitude going linearly to
        ``final_magnitude_n`` if given.  Returns the final state; raises ConvergenceError if
        the integrator fails or the knee leaves the joint's range."""
        ws = self._one
        status, x, self._step, evaluations = integrator.integrate(
            np.asarray(x0, dtype=float), float(duration), self._step, self.rtol, self.atol, self.max_steps,
            self._free, self._q, *self._load_arguments(load, final_magnitude_n), ws.q, ws.v, ws.magnitude,
            ws.scratch, ws.kernel_outputs, self._stiffness.scratch, self._stiffness.outputs, *ws.inputs)
        self.evaluations += evaluations
        if status != integrator.SUCCEEDED or not np.all(np.isfinite(x)):
            why = "too many steps" if status == integrator.TOO_MANY_STEPS else "the step size fell to nothing"
            raise ConvergenceError(f"forward simulation failed: {why}")
        q, _ = self.full_state(x)
        if np.any(q < self.model.lower) or np.any(q > self.model.upper):
            raise ConvergenceError("forward simulation left the joint's range")
        return x
