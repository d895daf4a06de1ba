"""Forward dynamics: ABA against Lagrange's equations by finite differences; energy
conservation without damping and contact."""

import dataclasses

import numpy as np
import pinocchio as pin
from acldss.knee.dynamics import ForwardSimulation, build_pinocchio
from acldss.knee.forces import potential_energy
from acldss.knee.kinematics import tibia_pose


def kinetic_energy(model, q, v):
    """From our own kinematics, independent of Pinocchio."""
    pose = tibia_pose(q)
    lin, omega = pose.twist(np.atleast_2d(v))
    arm = pose.R[0] @ model.tibia_com
    v_com = lin[0] + np.cross(omega[0], arm)
    inertia = pose.R[0] @ model.tibia_inertia @ pose.R[0].T
    return 0.5 * model.tibia_mass * v_com @ v_com + 0.5 * omega[0] @ inertia @ omega[0]


def gravity_energy(model, q):
    pose = tibia_pose(q)
    return -model.tibia_mass * (pose.R[0] @ model.tibia_com + pose.p[0]) @ model.gravity


def test_aba_satisfies_lagrange_equations(hanging_knee):
    knee = hanging_knee
    pm = build_pinocchio(knee)
    data = pm.createData()
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(3):
        q = np.r_[rng.uniform(-3e-3, 3e-3, 3), rng.uniform(0, 1.2), rng.uniform(-0.1, 0.1, 2)]
        v = rng.normal(0, 0.3, 6)
        tau = rng.normal(0, 5, 6)
        a = pin.aba(pm, data, q, v, tau)

        def momentum(qq, vv):
            return np.array([(kinetic_energy(knee, qq, vv + h * e) - kinetic_energy(knee, qq, vv - h * e)) / (2 * h)
                             for e in np.eye(6)])

        dp_dt = (momentum(q + h * v, v + h * a) - momentum(q - h * v, v - h * a)) / (2 * h)
        dT_dq = np.array([(kinetic_energy(knee, q + h * e, v) - kinetic_energy(knee, q - h * e, v)) / (2 * h)
                          for e in np.eye(6)])
        dV_dq = np.array([(gravity_energy(knee, q + h * e) - gravity_energy(knee, q - h * e)) / (2 * h)
                          for e in np.eye(6)])
        assert np.allclose(dp_dt - dT_dq + dV_dq, tau, atol=1e-4 * (1 + np.abs(tau).max()))


def test_energy_conserved_without_damping_and_contact(hanging_knee):
    knee = hanging_knee
    contact = dataclasses.replace(knee.contact, modulus=0.0, dissipation=0.0)
    bundles = dataclasses.replace(knee.bundles, damping=np.zeros(knee.n_bundles))
    model = dataclasses.replace(knee, contact=contact, bundles=bundles, damping=np.zeros(6))
    sim = ForwardSimulation(model, {}, rtol=1e-10, atol=1e-12)
    pm = build_pinocchio(model)
    data = pm.createData()

    def energy(x):
        q, v = x[:6], x[6:]
        return pin.computeKineticEnergy(pm, data, q, v) + potential_energy(model, q)[0]

    x0 = np.r_[0.001, -0.001, 0.0, 0.4, 0.02, -0.03, 0.01, 0.0, -0.01, 0.5, 0.1, 0.3]
    x1 = sim.run(x0, 0.2, method="DOP853")
    moved = np.abs(x1[:6] - x0[:6]).max()
    assert moved > 1e-3  # it really moved
    e0, e1 = energy(x0), energy(x1)
    assert abs(e1 - e0) <= 1e-6 * max(abs(e0), 1.0)
