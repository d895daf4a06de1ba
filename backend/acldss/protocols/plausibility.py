"""The knee's figures that the literature reports, computed, and the published values
beside them: what `bench/plausibility.py` prints and `tests/test_plausibility.py` asserts.

Every published value names its source.  "verify" marks a figure recalled from the
paper rather than read off it here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..knee.model import KneeModel, acl_deficient, with_activation
from .flexion import passive_flexion
from .lachman import acl_load_share, lachman
from .stress import simulate

ANGLES_DEG = (0.0, 15.0, 25.0, 30.0, 45.0, 60.0, 90.0)
FORCES_N = (0.0, 67.0, 89.0, 134.0)
SHARE_FORCE_N = 110.0
ROTATION_LEVELS_NM = (0.0, 1.25, 2.5)  # Moewis et al. 2016's rotometer torque


@dataclass(frozen=True)
class Published:
    low: float
    high: float
    source: str

    def holds(self, value: float) -> bool:
        return self.low <= value <= self.high

    def __str__(self) -> str:
        span = f">= {self.low:g}" if self.high == np.inf else f"{self.low:g} to {self.high:g}"
        return f"{span} ({self.source})"


PUBLISHED = {
    "intact_89n_25deg_mm": Published(3.0, 13.5, "Daniel et al. 1985, KT-1000 at 89 N, 120 normal knees; "
                                                "KT-2000 normals 4.38 mean"),
    "intact_89n_any_angle_mm": Published(1.0, 8.0, "Markolf et al. 1978 total AP laxity 3.7 / 5.5 / 4.8 mm at "
                                                   "0 / 20 / 90 deg bounds the anterior part; KT-2000 normals "
                                                   "1.78 mm at 75 deg"),
    "deficient_over_intact_to_30deg": Published(2.0, np.inf, "ACL section at least doubles anterior translation "
                                                             "at 0-30 deg in cadaver studies (e.g. Fukubayashi et "
                                                             "al. 1982; verify)"),
    "deficient_minus_intact_89n_90deg_mm": Published(2.0, np.inf, "after ACL section the anterior drawer at 90 deg "
                                                                  "still rises by several mm (Butler, Noyes & Grood "
                                                                  "1980; Fukubayashi 1982; verify)"),
    "deficient_peak_flexion_deg": Published(15.0, 30.0, "ACL-deficient laxity is greatest at 15-30 deg "
                                                        "(Lachman position; Torg 1976, Markolf 1978; verify)"),
    "rupture_difference_134n_mm": Published(6.0, 10.0, "IKDC 2000 grade C 6-10 mm; ACL-deficient patients "
                                                       "6.7 mm on average"),
    # the shares: cadaver knees in both studies, so the knee without muscle tone (``figures``)
    "acl_share_5deg": Published(0.6, np.inf, "Woo et al. 1999: near extension the ACL carries most of 110 N"),
    "acl_share_30deg": Published(0.8, np.inf, "Butler, Noyes & Grood 1980: the ACL gives about 85 % of the "
                                              "restraint to anterior drawer at 30 and 90 deg"),
    "acl_share_90deg": Published(0.8, np.inf, "Butler, Noyes & Grood 1980: about 85 % at 90 deg"),
    # rotation under 2.5 N m of internal torque in living knees (the model with its resting tone):
    # Moewis et al. 2016 (PLOS ONE 11:e0159600; models/knee/reference/rotation_varus_valgus.csv),
    # healthy knees 3.7 +- 1.4 deg at 30 deg and 4.0 +- 2.0 at 90 deg, ACL-deficient 8.7 +- 4.0 and
    # 9.3 +- 2.6 (the +- of unstated type): the intact ranges are the mean +- twice it; what the cut
    # adds lies from 0.5 deg (it adds some: p = 0.003 and 0.001) to the deficient mean plus its +-,
    # less the healthy mean
    "internal_rotation_2_5nm_30deg_deg": Published(0.9, 6.5, "Moewis et al. 2016: 3.7 +- 1.4 deg at 30 deg, "
                                                             "2.5 N m, in vivo"),
    "internal_rotation_2_5nm_90deg_deg": Published(0.0, 8.0, "Moewis et al. 2016: 4.0 +- 2.0 deg at 90 deg, "
                                                             "2.5 N m, in vivo"),
    "acl_cut_adds_internal_rotation_30deg_deg": Published(0.5, 9.0, "Moewis et al. 2016: ACL-deficient 8.7 +- 4.0 "
                                                                    "vs healthy 3.7 deg at 30 deg, 2.5 N m"),
    "acl_cut_adds_internal_rotation_90deg_deg": Published(0.5, 7.9, "Moewis et al. 2016: ACL-deficient 9.3 +- 2.6 "
                                                                    "vs healthy 4.0 deg at 90 deg, 2.5 N m"),
    "screw_home_deg": Published(3.0, 12.0, "external rotation over the last 30 deg of extension, about 5-10 deg "
                                           "(Freeman & Pinskerova 2005; verify)"),
}


def figures(knee: KneeModel) -> dict:
    """The knee's plausibility figures (intact and ACL-deficient Lachman-type tests across
    flexion, ACL load shares, screw-home), keyed as ``PUBLISHED``, plus the curves."""
    deficient = acl_deficient(knee)
    def curve(model, angle):
        result = lachman(model, angle, list(FORCES_N))
        return {f: result.at(f) for f in FORCES_N[1:]}

    intact_curve = {angle: curve(knee, angle) for angle in ANGLES_DEG}
    deficient_curve = {angle: curve(deficient, angle) for angle in ANGLES_DEG}
    rotation = {p.flexion_deg: p.internal_rotation_deg for p in passive_flexion(knee, 90.0, 0.0, 1.0).points}
    cadaver = without_tone(knee)  # the load-share studies tested cadaver knees: no muscle acts
    peak = max(ANGLES_DEG, key=lambda a: deficient_curve[a][134.0])
    internal = {(state, angle): simulate(model, "internal_rotation", angle, ROTATION_LEVELS_NM).points[-1].reading
                for state, model in (("intact", knee), ("deficient", deficient)) for angle in (30.0, 90.0)}
    return {
        "intact_89n_25deg_mm": intact_curve[25.0][89.0],
        "intact_89n_any_angle_mm": (min(intact_curve[a][89.0] for a in ANGLES_DEG),
                                    max(intact_curve[a][89.0] for a in ANGLES_DEG)),
        "deficient_over_intact_to_30deg": min(deficient_curve[a][89.0] / intact_curve[a][89.0]
                                              for a in ANGLES_DEG if a <= 30.0),
        "deficient_minus_intact_89n_90deg_mm": deficient_curve[90.0][89.0] - intact_curve[90.0][89.0],
        "deficient_peak_flexion_deg": peak,
        "rupture_difference_134n_mm": deficient_curve[25.0][134.0] - intact_curve[25.0][134.0],
        "acl_share_5deg": acl_load_share(cadaver, 5.0, SHARE_FORCE_N),
        "acl_share_30deg": acl_load_share(cadaver, 30.0, SHARE_FORCE_N),
        "acl_share_90deg": acl_load_share(cadaver, 90.0, SHARE_FORCE_N),
        "internal_rotation_2_5nm_30deg_deg": internal["intact", 30.0],
        "internal_rotation_2_5nm_90deg_deg": internal["intact", 90.0],
        "acl_cut_adds_internal_rotation_30deg_deg": internal["deficient", 30.0] - internal["intact", 30.0],
        "acl_cut_adds_internal_rotation_90deg_deg": internal["deficient", 90.0] - internal["intact", 90.0],
        "screw_home_deg": rotation[30.0] - rotation[0.0],
        "curves": {"intact": intact_curve, "acl_deficient": deficient_curve},
    }


def without_tone(knee: KneeModel) -> KneeModel:
    return with_activation(knee, dict.fromkeys(knee.muscles.names, 0.0))


def holds(key: str, value) -> bool:
    """Whether a figure (a value, or a (min, max) pair that must lie inside) holds."""
    published = PUBLISHED[key]
    return all(published.holds(v) for v in (value if isinstance(value, tuple) else (value,)))
