"""How a simulated test's curve moves with the bundles' parameters, without re-solving.

At each equilibrium the free coordinates' forces vanish, tau_f(q, theta) = 0, so a change
of a parameter theta moves the pose by dq = -K^-1 d(tau_f)/d(theta), K the exact stiffness
(``knee/stiffness.py``).  A bundle's force on the knee is -t g (its tension along its
length's gradient), and its tension t = k f(L / L0 - 1) is linear in the stiffness k and
depends on the reference strain eps_r through L0 = l_r / (1 + eps_r); so each pose's
sensitivity costs one stiffness evaluation and a 5 x 5 solve, where differencing the curve
costs a whole simulated test per parameter.  A meniscal horn's contact force is linear in
its modulus E (every face's pressure is), so d(tau_f)/dE at a fixed pose is exactly
(tau_f(2E) - tau_f(E)) / E: one more evaluation, on the knee with the horns' modulus doubled.
"""

from __future__ import annotations

import numpy as np

from ..knee.equilibrium import FREE_BUT_FLEXION
from ..knee.forces import ExternalLoad
from ..knee.ligaments import EPS_L, spring_force, spring_stiffness
from ..knee.model import KneeModel, meniscus_modulus_mpa, with_meniscus_modulus
from ..knee.stiffness import StiffnessWorkspace
from ..protocols.stress import StressTest

POSE_STEP = 1e-6  # of a unit pose change: the read-out is kinematics alone, smooth at this scale


def pose_sensitivity(knee: KneeModel, bundles: tuple[str, ...], q: np.ndarray, load: ExternalLoad | None,
                     ws: StiffnessWorkspace, doubled: StiffnessWorkspace | None = None) -> np.ndarray:
    """d(q)/d(stiffness_n, reference_strain) (6, 2n) of the equilibrium ``q`` under ``load``
    (flexion held: its row is zero), and d(q)/d(horn modulus, MPa) as a last column where
    ``doubled`` (the workspace of the knee with its horns' modulus doubled) is given."""
    index = np.array([knee.bundles.names.index(b) for b in bundles])
    tau, jac = ws.evaluate(q, load)
    k = knee.bundles.stiffness[index]
    l0 = knee.bundles.zero_load_length[index]
    length = ws.lengths[index]
    strain = length / l0 - 1.0
    dt_dk = spring_force(strain, k, EPS_L) / k
    # dt/d(eps_r) = t'(strain) * d(strain)/d(L0) * d(L0)/d(eps_r) = t' (-L / L0^2) (-L0 / (1 + eps_r))
    dt_deps = spring_stiffness(strain, k, EPS_L) * length / l0 / (1.0 + knee.reference_strain[index])
    g = ws.gradient[index]  # (n, 6)
    dtau = -np.concatenate([g * dt_dk[:, None], g * dt_deps[:, None]]).T  # (6, 2n)
    if doubled is not None:
        horn = (doubled.evaluate(q, load)[0] - tau) / meniscus_modulus_mpa(knee)
        dtau = np.hstack([dtau, horn[:, None]])
    free = list(FREE_BUT_FLEXION)
    dq = np.zeros((6, dtau.shape[1]))
    dq[free] = -np.linalg.solve(jac[np.ix_(free, free)], dtau[free])
    return dq


def curve_sensitivities(knee: KneeModel, bundles: tuple[str, ...], test: StressTest, levels, q0: np.ndarray,
                        poses: list[np.ndarray], meniscus: bool = False) -> np.ndarray:
    """d(reading)/d(stiffness_n, reference_strain) of the named bundles (columns: every
    stiffness, then every strain, then with ``meniscus`` the horns' modulus in MPa) at each
    of ``test``'s load levels (rows), from the curve's unloaded pose ``q0`` and loaded ``poses``."""
    ws = StiffnessWorkspace(knee)
    doubled = StiffnessWorkspace(with_meniscus_modulus(knee, 2.0 * meniscus_modulus_mpa(knee))) if meniscus else None
    d0 = pose_sensitivity(knee, bundles, q0, None, ws, doubled)
    rows = []
    for level, q in zip(levels, poses, strict=True):
        dq = d0 if not level else pose_sensitivity(knee, bundles, q, test.load_at(knee, float(level)), ws, doubled)
        row = []
        for c in range(dq.shape[1]):  # the read-out's directional derivative along the pose change
            scale = POSE_STEP / max(np.abs(dq[:, c]).max(), np.abs(d0[:, c]).max(), 1e-300)
            plus = test.read(knee, q0 + scale * d0[:, c], q + scale * dq[:, c])
            minus = test.read(knee, q0 - scale * d0[:, c], q - scale * dq[:, c])
            row.append((plus - minus) / (2.0 * scale))
        rows.append(row)
    return np.array(rows)
