"""Published cadaver laxity measurements (models/knee/reference/*.csv) as typed rows.

The rows are the targets a calibration fits the knee's free parameters to, weighted by
their SD and with part held out; a wrong unit, an unknown protocol or a row that cannot be
traced to its paper would fit silently and badly, so a file with one is refused whole,
naming the file and line.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

from ..resources import KNEE_MODELS

DEFAULT_DIRECTORY = KNEE_MODELS / "reference"

COLUMNS = ("protocol", "state", "flexion_deg", "load", "load_value", "load_unit", "measure", "mean", "sd", "n", "unit",
           "source_location", "recalled", "notes", "subjects")
# Whom a row measured: a cadaver knee has no muscle tone; a living one (an in-vivo rotation
# test, an arthrometer on a patient) has the resting tone a model of the living knee carries.
SUBJECTS = frozenset({"cadaver", "in_vivo"})
PROTOCOLS = frozenset({"anterior_drawer", "posterior_drawer", "varus", "valgus", "internal_rotation",
                       "external_rotation", "pivot_shift", "lachman"})
# Cumulative sectioning states are named by everything cut; the README says what each means.
STATES = frozenset({"intact", "acl_deficient", "acl_am_bundle_deficient", "acl_pl_bundle_deficient",
                    "acl_all_deficient", "acl_all_itb_harvest_deficient", "acl_all_itb_harvest_deep_itb_deficient",
                    "pcl_deficient", "acl_pcl_deficient", "mcl_deficient", "lcl_deficient", "plc_deficient",
                    "pcl_plc_deficient"})
# Each measure has one unit, so a row in the wrong unit is refused rather than converted.
MEASURE_UNITS = {
    "anterior_translation": "mm",
    "posterior_translation": "mm",
    "lateral_compartment_anterior_translation": "mm",
    "coupled_anterior_translation": "mm",
    "internal_rotation": "deg",
    "external_rotation": "deg",
    "valgus_rotation": "deg",
    "varus_rotation": "deg",
    "acl_force": "N",
    "acl_am_bundle_force": "N",
    "acl_pl_bundle_force": "N",
    "acl_strain": "%",
    "acl_am_bundle_strain": "%",
}
LOAD_UNITS = frozenset({"N", "N m"})
# A single load ("134") or a combined one ("10+5": valgus moment + internal torque, in the order the load key names).
LOAD_VALUE = re.compile(r"\d+(\.\d+)?(\+\d+(\.\d+)?)*")
CITATION_PREFIX = "# citation:"


@dataclass(frozen=True)
class Row:
    """One published mean, with where it was read, so a fit residual can be traced back to its paper."""

    protocol: str
    state: str
    flexion_deg: float | None  # None: the source does not state it (e.g. a dynamic pivot shift over 15-90 deg)
    load: str
    load_value: str  # "" for manual or dynamic loads whose magnitude the source does not give
    load_unit: str
    measure: str
    mean: float
    sd: float | None  # None: no SD stated (a bare mean, or a +/- of unstated type, recorded in notes)
    n: int | None
    unit: str
    source_location: str
    recalled: bool
    notes: str
    subjects: str  # one of SUBJECTS
    citation: str
    file: str
    line: int


def load_corpus(directory: Path | str | None = None) -> list[Row]:
    """Every row of every CSV directly in `directory` (subdirectories hold other schemas and are not read)."""
    directory = Path(directory) if directory is not None else DEFAULT_DIRECTORY
    paths = sorted(directory.glob("*.csv"))
    if not paths:
        raise ValueError(f"{directory}: no reference CSV files")
    return [row for path in paths for row in _read(path)]


def _read(path: Path) -> list[Row]:
    citation, header, rows = "", None, []
    for number, text in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        where = f"{path.name}:{number}"
        if text.startswith("#"):
            if header is None and text.startswith(CITATION_PREFIX):
                citation = text[len(CITATION_PREFIX):].strip()
            continue
        if not text.strip():
            continue
        fields = next(csv.reader([text]))
        if header is None:
            if tuple(fields) != COLUMNS:
                raise ValueError(f"{where}: header must be {','.join(COLUMNS)}")
            if not citation:
                raise ValueError(f"{where}: no '{CITATION_PREFIX}' comment line before the header")
            header = fields
            continue
        if len(fields) != len(COLUMNS):
            raise ValueError(f"{where}: {len(fields)} fields, expected {len(COLUMNS)}")
        rows.append(_row(dict(zip(COLUMNS, fields, strict=True)), citation, path.name, number, where))
    if header is None:
        raise ValueError(f"{path.name}: no header line")
    return rows


def _row(cells: dict[str, str], citation: str, file: str, line: int, where: str) -> Row:
    def bad(reason: str) -> ValueError:
        return ValueError(f"{where}: {reason}")

    protocol, state, measure, unit = cells["protocol"], cells["state"], cells["measure"], cells["unit"]
    if protocol not in PROTOCOLS:
        raise bad(f"protocol {protocol!r} is not one of {', '.join(sorted(PROTOCOLS))}")
    if state not in STATES:
        raise bad(f"state {state!r} is not one of {', '.join(sorted(STATES))}")
    if measure not in MEASURE_UNITS:
        raise bad(f"measure {measure!r} is not one of {', '.join(sorted(MEASURE_UNITS))}")
    if unit != MEASURE_UNITS[measure]:
        raise bad(f"{measure} must be in {MEASURE_UNITS[measure]!r}, not {unit!r}")
    load_value, load_unit = cells["load_value"], cells["load_unit"]
    if not cells["load"]:
        raise bad("load is empty")
    if load_value and not LOAD_VALUE.fullmatch(load_value):
        raise bad(f"load_value {load_value!r} is not a number or numbers joined by '+'")
    if load_unit not in LOAD_UNITS and (load_value or load_unit):
        raise bad(f"load_unit {load_unit!r} is not one of {', '.join(sorted(LOAD_UNITS))}")
    if not cells["source_location"]:
        raise bad("source_location is empty: every number names where it was read")
    if cells["subjects"] not in SUBJECTS:
        raise bad(f"subjects must be one of {', '.join(sorted(SUBJECTS))}, not {cells['subjects']!r}")
    if cells["recalled"] not in ("true", "false"):
        raise bad(f"recalled must be 'true' or 'false', not {cells['recalled']!r}")
    flexion = _number(cells["flexion_deg"], "flexion_deg", bad, required=False)
    if flexion is not None and not -10.0 <= flexion <= 150.0:
        raise bad(f"flexion_deg {flexion:g} is outside -10 to 150")
    sd = _number(cells["sd"], "sd", bad, required=False)
    if sd is not None and sd < 0:
        raise bad("sd is negative")
    n = cells["n"]
    if n and not (n.isdigit() and int(n) > 0):
        raise bad(f"n {n!r} is not a positive integer")
    return Row(protocol=protocol, state=state, flexion_deg=flexion, load=cells["load"], load_value=load_value,
               load_unit=load_unit, measure=measure, mean=_number(cells["mean"], "mean", bad, required=True), sd=sd,
               n=int(n) if n else None, unit=unit, source_location=cells["source_location"],
               recalled=cells["recalled"] == "true", notes=cells["notes"], subjects=cells["subjects"], citation=citation,
               file=file, line=line)


def _number(text: str, name: str, bad, *, required: bool) -> float | None:
    if not text:
        if required:
            raise bad(f"{name} is empty")
        return None
    try:
        value = float(text)
    except ValueError:
        raise bad(f"{name} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise bad(f"{name} {text!r} is not finite")
    return value
