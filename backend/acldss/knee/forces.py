"""Generalised forces on the tibia: ligaments, muscles, contact, gravity, an external load.

``evaluate`` is the one hot path shared by both solvers: a batch of configurations in,
the generalised forces and every element's state out.  Batching lets the static solver
build its finite-difference Jacobian in a single call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import ligaments as lig
from . import muscles as mus
from .contact import ContactState
from .kinematics import FLEXION, Pose, cross, cross_matrix, tibia_pose
from .model import KneeModel


@dataclass(frozen=True)
class ExternalLoad:
    """A force of ``magnitude_n`` on a tibial point, along a direction fixed in the tibia."""

    point: np.ndarray  # tibia frame, m
    direction: np.ndarray  # tibia frame, unit
    magnitude_n: float | np.ndarray

    def wrench(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        arm = np.einsum("bij,j->bi", pose.R, self.point)
        force = np.einsum("bij,j->bi", pose.R, self.direction) * np.reshape(self.magnitude_n, (-1, 1))
        return force, cross(arm, force)


@dataclass(frozen=True)
class Evaluation:
    tau: np.ndarray  # (B,6)
    pose: Pose
    lengths: np.ndarray  # bundles then muscles (B,E)
    strains: np.ndarray  # bundles (B,n)
    tensions: np.ndarray  # bundles then muscles (B,E)
    contact: ContactState


def gravity_wrench(model: KneeModel, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    weight = model.tibia_mass * model.gravity
    return weight, (pose.R @ model.tibia_com) @ cross_matrix(weight)


def evaluate(model: KneeModel, q, v=None, load: ExternalLoad | None = None, gravity: bool = True) -> Evaluation:
    """Forces at configurations ``q`` (B,6) and, for damping, rates ``v`` (B,6)."""
    q = np.atleast_2d(q)
    if v is not None:
        v = np.atleast_2d(v)
    pose = tibia_pose(q)
    path = model.paths.evaluate(pose, q, v)
    n = model.n_bundles
    b, m = model.bundles, model.muscles
    strain = path.lengths[:, :n] / b.zero_load_length - 1.0
    tension = np.empty_like(path.lengths)
    if path.rates is None:
        tension[:, :n] = lig.spring_force(strain, b.stiffness)
    else:
        tension[:, :n] = lig.total_force(strain, path.rates[:, :n] / b.zero_load_length, b.stiffness, b.damping)
    tension[:, n:] = mus.tendon_force(path.lengths[:, n:], m.fmax, m.optimal_length, m.slack_length,
                                      m.pennation, m.activation)
    force, moment, patella_flexion = model.paths.wrench(pose, path, tension)
    contact = model.contact.evaluate(pose, v)
    force, moment = force + contact.force, moment + contact.moment
    if gravity:
        gf, gm = gravity_wrench(model, pose)
        force, moment = force + gf, moment + gm
    if load is not None:
        lf, lm = load.wrench(pose)
        force, moment = force + lf, moment + lm
    tau = pose.generalized(force, moment)
    tau[:, FLEXION] += patella_flexion
    if v is not None:
        tau -= model.damping * v
    return Evaluation(tau, pose, path.lengths, strain, tension, contact)


def potential_energy(model: KneeModel, q) -> np.ndarray:
    """Stored energy of ligaments, muscles, contact and gravity (J); its negative gradient
    is ``evaluate(...).tau`` without damping or external load."""
    q = np.atleast_2d(q)
    pose = tibia_pose(q)
    lengths = model.paths.evaluate(pose, q).lengths
    n = model.n_bundles
    b, m = model.bundles, model.muscles
    strain = lengths[:, :n] / b.zero_load_length - 1.0
    energy = lig.strain_energy(strain, b.stiffness, b.zero_load_length).sum(axis=1)
    energy += mus.elastic_energy(lengths[:, n:], m.fmax, m.optimal_length, m.slack_length, m.pennation,
                                 m.activation).sum(axis=1)
    energy += model.contact.energy(pose)
    com = np.einsum("bij,j->bi", pose.R, model.tibia_com) + pose.p
    return energy - model.tibia_mass * com @ model.gravity
