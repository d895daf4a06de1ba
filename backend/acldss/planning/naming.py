"""A candidate reconstruction in a surgeon's words ("single bundle, patellar tendon, tibial
tunnel 3 mm posterior of the native anteromedial footprint at 35 % AP / 45 % ML, femoral
tunnel at the native site, 40 N at 30° flexion"), made once here from the candidate's own
fields so that the web app, the report, the CLI and the viewer say the same thing; the
code (``sb-t3-p40-bptb``) stays the candidate's id.

Offsets are from the native attachments the graft replaces (``planning.graft``): the
anteromedial bundle's for a single bundle or an augmentation, both bundles' for a double
graft; tibial [anterior, lateral], femoral [anterior, superior, lateral] mm.
"""

from __future__ import annotations

KIND_LABEL = {"single": "single bundle", "double": "double bundle",
              "am_augmentation": "anteromedial augmentation (native pACL kept)"}
GRAFT_LABEL = {"bptb": "patellar tendon", "hamstring": "quadrupled hamstring", "quadriceps": "quadriceps tendon",
               "native": "graft as stiff as the native ACL", "custom": "custom graft"}
TIBIAL_DIRECTIONS = (("anterior", "posterior"), ("lateral", "medial"))
FEMORAL_DIRECTIONS = (("anterior", "posterior"), ("superior", "inferior"), ("lateral", "medial"))


def millimetres(value: float) -> str:
    """A distance to a tenth of a millimetre, without a trailing ".0"."""
    return f"{abs(value):.1f}".removesuffix(".0")


def _listed(parts: list[str]) -> str:
    return parts[0] if len(parts) == 1 else f"{', '.join(parts[:-1])} and {parts[-1]}"


def shift(offset_mm, directions, origin: str) -> str:
    """Where a point lies from ``origin``: "3 mm posterior and 1.5 mm lateral of the
    native site", or "at the native site" when it is (to 0.1 mm) there."""
    parts = [f"{millimetres(v)} mm {ahead if v > 0 else behind}"
             for v, (ahead, behind) in zip(offset_mm, directions, strict=True) if abs(v) >= 0.05]
    return f"{_listed(parts)} of {origin}" if parts else f"at {origin}"


def graft_words(graft: str, stiffness_n_per_mm: float | None = None) -> str:
    if graft == "custom" and stiffness_n_per_mm is not None:
        return f"custom graft of {stiffness_n_per_mm:g} N/mm"
    return GRAFT_LABEL.get(graft, graft)


def tension_words(pretension_n: float | None, fixation_flexion_deg: float | None,
                  resting_length_change_pct: float | None) -> str:
    if pretension_n is not None:
        at = "" if fixation_flexion_deg is None else f" at {fixation_flexion_deg:g}° flexion"
        return f"{pretension_n:g} N{at}"
    change = resting_length_change_pct or 0.0
    if change == 0:
        return "the native resting length"
    return f"resting length {abs(change):g} % {'shorter' if change < 0 else 'longer'} than native"


def candidate_name(c) -> str:
    """The words for a candidate result (``CandidateResult`` or anything with its fields)."""
    double = c.kind == "double"
    tibial = shift(c.tibial_offset_mm, TIBIAL_DIRECTIONS,
                   "the native footprints" if double else "the native anteromedial footprint")
    pct = c.tibial_position_pct
    if pct:
        where = f"{pct['anterior_posterior']:.0f} % AP / {pct['medial_lateral']:.0f} % ML"
        tibial += f", the anteromedial at {where}" if double else f" at {where}"
    femoral = shift(c.femoral_offset_mm, FEMORAL_DIRECTIONS, "the native sites" if double else "the native site")
    tunnels = "tunnels" if double else "tunnel"
    return ", ".join([KIND_LABEL.get(c.kind, c.kind), graft_words(c.graft, c.stiffness_n_per_mm),
                      f"tibial {tunnels} {tibial}", f"femoral {tunnels} {femoral}",
                      tension_words(c.pretension_n, c.fixation_flexion_deg, c.resting_length_change_pct)])
