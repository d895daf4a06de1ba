"""The generic knee (the default, models/knee/generic.toml) against published laxity and
kinematics (reference-data.md section 5-6); tests/test_plausibility.py holds its candidate
successor, the anatomic knee, to the fuller set."""

import numpy as np
import pytest
from acldss.protocols.flexion import passive_flexion
from acldss.protocols.lachman import acl_load_share, lachman


def translation_at(result, force):
    return next(p.anterior_translation_mm for p in result.points if p.force_n == force)


@pytest.fixture(scope="module")
def flexion_sweep(knee):
    return passive_flexion(knee, 80.0, 0.0, 2.0).points


def test_intact_translation_at_89n_in_kt1000_normal_range(knee):
    # Daniel et al. 1985: KT-1000 at 89 N in 120 normal knees, 3-13.5 mm
    assert 3.0 <= translation_at(lachman(knee, 25.0, [0, 89]), 89) <= 13.5


@pytest.fixture(scope="module")
def rupture_difference_134n(knee, acl_deficient_knee):
    intact = translation_at(lachman(knee, 25.0, [0, 134]), 134)
    deficient = translation_at(lachman(acl_deficient_knee, 25.0, [0, 134]), 134)
    return deficient - intact


def test_acl_rupture_adds_more_than_3mm_at_134n(rupture_difference_134n):
    # IKDC 2000: an injured-minus-normal difference over 3 mm is the usual rupture threshold
    assert rupture_difference_134n > 3.0


def test_acl_rupture_reads_ikdc_grade_c(rupture_difference_134n):
    # IKDC 2000 grade C: 6-10 mm injured minus normal; ACL-deficient patients average 6.7 mm
    assert 6.0 <= rupture_difference_134n <= 10.0


def test_acl_carries_most_of_an_anterior_load_near_extension(knee):
    # Woo et al. 1999: near extension the ACL carries most of a 110 N anterior load
    assert acl_load_share(knee, 5.0, 110.0) >= 0.6


def test_acl_strain_highest_near_extension(flexion_sweep):
    acl = [np.mean([p.ligaments[b].strain for b in ("aACL", "pACL")]) for p in flexion_sweep]
    angles = [p.flexion_deg for p in flexion_sweep]
    assert angles[int(np.argmax(acl))] <= 20.0


def test_pcl_strain_rises_with_flexion(flexion_sweep):
    by_angle = {p.flexion_deg: np.mean([p.ligaments[b].strain for b in ("aPCL", "pPCL")])
                for p in flexion_sweep}
    assert by_angle[80.0] > by_angle[40.0] > by_angle[0.0]


def test_screw_home_external_rotation_in_last_30_degrees(flexion_sweep):
    rotation = {p.flexion_deg: p.internal_rotation_deg for p in flexion_sweep}
    # extending from 30 to 0 deg, the tibia rotates externally (internal rotation falls)
    assert rotation[0.0] < rotation[30.0] - 1.0
