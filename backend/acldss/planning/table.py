"""Table 3.4 as text: per combination of the other choices, a row per tibial position, a
column per ligament and the total, the smallest value of each column marked."""

from __future__ import annotations

from itertools import groupby

from .naming import KIND_LABEL
from .result import CandidateResult, PlanResult


def _setting(entry: CandidateResult) -> tuple:
    return entry.kind, tuple(entry.femoral_offset_mm), entry.tension_value, entry.graft


def _label(setting: tuple) -> str:
    kind, femoral, tension, graft = setting
    femur = "" if not any(femoral) else f", femoral offset {list(femoral)} mm"
    return f"{KIND_LABEL[kind]}, {graft}, tension {tension:g}{femur}"


def strain_error_tables(result: PlanResult) -> str:
    entries = sorted(result.candidates, key=lambda e: (_setting(e), e.id))
    positions = {tuple(p): i for i, p in enumerate(result.options.tibial_offsets_mm)}
    columns = [*result.reference.curves.strain, "total"]
    out = []
    for setting, group in groupby(entries, key=_setting):
        rows = sorted(group, key=lambda e: positions[tuple(e.tibial_offset_mm)])
        best = {c: min((r.strain_error[c] for r in rows if r.strain_error[c] is not None), default=None)
                for c in columns}
        out.append(_label(setting))
        out.append(f"{'pos':>3s} {'offset mm':>13s} " + " ".join(f"{c:>7s}" for c in columns))
        for r in rows:
            cells = []
            for c in columns:
                v = r.strain_error[c]
                cells.append(f"{'—':>7s}" if v is None else f"{v:6.3f}{'*' if v == best[c] else ' '}")
            a, lat = r.tibial_offset_mm
            out.append(f"{positions[tuple(r.tibial_offset_mm)]:3d} {f'[{a:+.1f}, {lat:+.1f}]':>13s} "
                       + " ".join(cells))
        out.append("")
    return "\n".join(out) + "* the smallest in its column; 0 is the native footprint, 1-8 the octagon's vertices " \
                            "from anterior turning lateral"
