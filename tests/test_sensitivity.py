"""The Lachman curve's parameter sensitivities (implicit function theorem at each
equilibrium) against central differences of the re-solved curve."""

import numpy as np
from acldss.calibration.sensitivity import curve_sensitivities
from acldss.knee.model import with_bundle_parameters
from acldss.protocols.lachman import anterior_translation_mm, lachman_poses

BUNDLES = ("aMCL", "pPCL", "iMCL")
FORCES = [0.0, 30.0, 67.0, 89.0, 134.0]


def test_sensitivities_are_the_curves_derivatives(acl_deficient_knee):
    """The differences re-solve every equilibrium to 1e-3 N, so their steps must be large
    enough that this tolerance stays below the change (0.1 % of a stiffness, 1e-4 of strain):
    they agree with the exact derivative within their own truncation, 1 %."""
    knee = acl_deficient_knee
    q0, poses = lachman_poses(knee, 25.0, FORCES)
    exact = curve_sensitivities(knee, BUNDLES, FORCES, q0, poses)
    index = [knee.bundles.names.index(b) for b in BUNDLES]
    k0, e0 = knee.bundles.stiffness[index], knee.reference_strain[index]

    def curve(k, e):
        varied = with_bundle_parameters(knee, BUNDLES, k, e)
        a, b = lachman_poses(varied, 25.0, FORCES, (q0, poses))
        return np.array([anterior_translation_mm(varied, a, q) for q in b])

    numeric = np.empty_like(exact)
    for j in range(len(BUNDLES)):
        step = np.zeros(len(BUNDLES))
        step[j] = 1e-3 * k0[j]
        numeric[:, j] = (curve(k0 + step, e0) - curve(k0 - step, e0)) / (2 * step[j])
        step[j] = 1e-4
        numeric[:, len(BUNDLES) + j] = (curve(k0, e0 + step) - curve(k0, e0 - step)) / (2e-4)
    assert np.abs(exact[0]).max() == 0.0  # the unloaded level reads zero whatever the parameters
    assert np.abs(exact - numeric).max() <= 0.01 * np.abs(numeric).max()
    assert np.all(exact[1:] < 0.0)  # a stiffer or tighter restraint always lessens the laxity
