"""The anatomic knee (models/knee/anatomic.toml) against the published figures that
acldss.protocols.plausibility names (sources there), across flexion, intact and
ACL-deficient, and the ligaments' behaviour through passive flexion (reference-data.md
section 6)."""

import numpy as np
import pytest
from acldss.knee.model import acl_deficient
from acldss.protocols.flexion import passive_flexion
from acldss.protocols.lachman import lachman
from acldss.protocols.plausibility import PUBLISHED, figures, holds


@pytest.fixture(scope="module")
def result(knee):
    return figures(knee)


# The anatomic knee turns about 12-16 deg under 2.5 N m and its ACL's cut adds 14-21 deg where living
# knees turn 4 and the cut adds 5: its ACL stands in for structures it does not have (issue "One real
# knee", whose measured knee is to replace it).
TOO_LOOSE_IN_ROTATION = pytest.mark.xfail(strict=True, reason="the anatomic knee is too loose in internal rotation")
ROTATION_FIGURES = {key for key in PUBLISHED if "internal_rotation" in key}


@pytest.mark.parametrize("key", [pytest.param(k, marks=TOO_LOOSE_IN_ROTATION) if k in ROTATION_FIGURES else k
                                 for k in PUBLISHED])
def test_figure_lies_in_its_published_range(result, key):
    assert holds(key, result[key]), f"{key} = {result[key]}; published {PUBLISHED[key]}"


@pytest.fixture(scope="module")
def flexion_sweep(knee):
    return {p.flexion_deg: p for p in passive_flexion(knee, 90.0, 0.0, 1.0).points}


def strain(point, bundle):
    return point.ligaments[bundle].strain


def test_posterolateral_bundle_tight_in_extension_anteromedial_in_flexion(flexion_sweep):
    # reference-data section 6: the anteromedial bundle is tight in flexion, the
    # posterolateral in extension, and the ACL is loosest at about 40-50 deg
    pl = {a: strain(p, "pACL") for a, p in flexion_sweep.items()}
    am = {a: strain(p, "aACL") for a, p in flexion_sweep.items()}
    assert max(pl, key=pl.get) <= 10.0 and pl[0.0] > am[0.0] > 0.0
    assert am[90.0] > 0.0 > pl[90.0]
    acl = {a: strain(p, "aACL") + strain(p, "pACL") for a, p in flexion_sweep.items()}
    assert 30.0 <= min(acl, key=acl.get) <= 70.0


def test_pcl_strain_rises_with_flexion(flexion_sweep):
    pcl = {a: strain(p, "aPCL") + strain(p, "pPCL") for a, p in flexion_sweep.items()}
    assert pcl[90.0] > pcl[45.0] > pcl[0.0]


def test_screw_home_comes_from_the_extension_facet(knee):
    """Without the medial extension facet (one sphere per condyle) the last 30 deg of
    extension bring no external rotation of at least 3 deg."""
    from acldss.knee.model import with_spec

    data = knee.spec.model_dump()
    data["contact"]["compartments"][0]["extension_facet"] = None
    spheres = with_spec(knee, type(knee.spec).model_validate(data))
    sweep = {p.flexion_deg: p.internal_rotation_deg for p in passive_flexion(spheres, 30.0, 0.0, 1.0).points}
    assert sweep[30.0] - sweep[0.0] < 3.0


def test_a_knee_with_a_slack_lcl_stays_on_its_plateaus(knee):
    """An ACL-deficient knee whose LCL is 30 % slack (as a fit to a very lax patient may
    leave it) flexes from 90 deg to extension with each condyle's centre over its own
    plateau, held there by the eminences and the meniscal horns (with the eminences alone,
    before the lateral horn, it was the eminences that kept it from sliding 18 mm off)."""
    from acldss.knee.kinematics import tibia_pose
    from acldss.knee.model import with_spec
    from acldss.protocols.flexion import flexion_poses

    data = knee.spec.model_dump()
    next(b for b in data["ligaments"] if b["name"] == "LCL")["reference_strain"] = -0.3
    for eminence in (True, False):
        if not eminence:
            for c in data["contact"]["compartments"]:
                c["eminence"] = None
        slack = acl_deficient(with_spec(knee, type(knee.spec).model_validate(data)))
        _, poses = flexion_poses(slack, 90.0, 0.0, 5.0)
        pose = tibia_pose(poses)
        for c in slack.spec.contact.compartments:
            centre = np.einsum("bji,bj->bi", pose.R, np.array(c.condyle_center_mm) * 1e-3 - pose.p) * 1e3
            assert np.all(np.abs(centre[:, 2] - c.plateau_center_mm[2]) < c.plateau_ml_mm / 2), (c.name, eminence)


def test_a_guarding_patient_reads_less_laxity(knee):
    # hamstring co-contraction restrains anterior drawer (Li et al. 1999; verify)
    deficient = acl_deficient(knee)
    relaxed = lachman(deficient, 25.0, [0, 134]).points[-1].anterior_translation_mm
    guarding = lachman(deficient, 25.0, [0, 134], tone="guarding").points[-1].anterior_translation_mm
    assert guarding < relaxed - 1.0
    assert np.isfinite(guarding)
