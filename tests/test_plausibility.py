"""The generic knee against published laxity and kinematics (reference-data.md section 5-6).

Where the generic knee cannot show a property yet, the test is marked xfail(strict=True)
with the reason: it still runs, and it fails loudly the day the model starts to pass it.
"""

import numpy as np
import pytest

from acldss.knee.forces import evaluate
from acldss.protocols.flexion import passive_flexion
from acldss.protocols.lachman import lachman, lachman_load
from acldss.knee import equilibrium


def translation_at(result, force):
    return next(p["anterior_translation_mm"] for p in result["points"] if p["force_n"] == force)


@pytest.fixture(scope="module")
def flexion_sweep(knee):
    return passive_flexion(knee, 80.0, 0.0, 2.0)["points"]


@pytest.mark.xfail(strict=True, reason="generic knee reads 2.6 mm at 89 N, just under the 3 mm lower bound")
def test_intact_translation_at_89n_in_kt1000_normal_range(knee):
    # Daniel et al. 1985: KT-1000 at 89 N in 120 normal knees, 3-13.5 mm
    assert 3.0 <= translation_at(lachman(knee, 25.0, [0, 89]), 89) <= 13.5


def test_acl_rupture_adds_more_than_3mm_at_134n(knee, acl_deficient_knee):
    # IKDC 2000: an injured-minus-normal difference over 3 mm is the usual rupture threshold
    intact = translation_at(lachman(knee, 25.0, [0, 134]), 134)
    deficient = translation_at(lachman(acl_deficient_knee, 25.0, [0, 134]), 134)
    assert deficient - intact > 3.0


@pytest.mark.xfail(strict=True, reason="the ACL takes about 45 % of a 110 N load at 5 deg; the dished medial "
                   "plateau and muscle tone take the rest")
def test_acl_carries_most_of_an_anterior_load_near_extension(knee):
    # Woo et al. 1999: near extension the ACL carries most of a 110 N anterior load.  The ACL's
    # share: the increase of its force component resisting the load, over the load.
    flexion = np.radians(5.0)
    q0 = equilibrium.unloaded_pose(knee, flexion)
    q1 = equilibrium.solve(knee, q0, lachman_load(knee, 110.0))

    def acl_resistance(q):
        ev = evaluate(knee, q)
        pull = 0.0
        for name in ("aACL", "pACL"):
            i = knee.bundles.names.index(name)
            # a straight bundle: the force on the tibia points from the tibial to the femoral attachment
            tib = ev.pose.to_femur(np.array([knee.spec.ligaments[i].tibia_mm]) * 1e-3)[0, 0]
            fem = np.array(knee.spec.ligaments[i].femur_mm) * 1e-3
            direction = (fem - tib) / np.linalg.norm(fem - tib)
            pull -= ev.tensions[0, i] * direction @ ev.pose.R[0, :, 0]
        return pull

    share = (acl_resistance(q1) - acl_resistance(q0)) / 110.0
    assert share >= 0.6


@pytest.mark.xfail(strict=True, reason="with Lenhart's attachments on spherical condyles the anteromedial "
                   "bundle lengthens with flexion, so the ACL's strain peaks at 80 deg, not near extension")
def test_acl_strain_highest_near_extension(flexion_sweep):
    acl = [np.mean([p["ligaments"][b]["strain"] for b in ("aACL", "pACL")]) for p in flexion_sweep]
    angles = [p["flexion_deg"] for p in flexion_sweep]
    assert angles[int(np.argmax(acl))] <= 20.0


def test_pcl_strain_rises_with_flexion(flexion_sweep):
    by_angle = {p["flexion_deg"]: np.mean([p["ligaments"][b]["strain"] for b in ("aPCL", "pPCL")])
                for p in flexion_sweep}
    assert by_angle[80.0] > by_angle[40.0] > by_angle[0.0]


def test_screw_home_external_rotation_in_last_30_degrees(flexion_sweep):
    rotation = {p["flexion_deg"]: p["internal_rotation_deg"] for p in flexion_sweep}
    # extending from 30 to 0 deg, the tibia rotates externally (internal rotation falls)
    assert rotation[0.0] < rotation[30.0] - 1.0
