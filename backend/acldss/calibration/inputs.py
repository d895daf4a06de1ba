"""What a surgeon brings to a calibration: the patient, MRI ligament lengths and Lachman
tests.  These pydantic schemas are the API's too; every rejection names its field."""

from __future__ import annotations

import csv
import io
import json
import math
from datetime import date as Date
from pathlib import Path
from typing import Annotated, Literal, Union

from pydantic import ConfigDict, Field, ValidationError, field_validator, model_validator

from ..knee.schema import ClosedModel, ModelFileError
from ..protocols.stress import TESTS, StressTest

CSV_COLUMNS = ("force_n", "anterior_translation_mm")

# Table 3.1 (dissertation, 30 patients, MRI) gives these ranges in cm: ACL 2.3-4.1, PCL
# 3.2-3.8, MCL 6-12.7, LCL 5-6.  Inputs are accepted from half the minimum to twice the
# maximum: wide enough for any patient, narrow enough to catch centimetres typed as mm.
MRI_LIMITS_MM = {"acl_length_mm": (11.5, 82.0), "pcl_length_mm": (16.0, 76.0),
                 "mcl_length_mm": (30.0, 254.0), "lcl_length_mm": (25.0, 120.0)}
MIN_LACHMAN_POINTS = 3  # unloaded and two loads: a curve, not a line
MAX_POINTS = 50  # a manual test has 3-10 readings; 50 is any instrument's log, not an attack's
MAX_FORCE_N = 500.0  # far above any arthrometer (KT-1000: 134 N by hand)
MAX_TRANSLATION_MM = 40.0  # beyond any knee, intact or torn


class FiniteInput(ClosedModel):
    """Closed, and NaN or Infinity refused in every float, naming the field."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Patient(FiniteInput):
    """The body size and side the model is personalised to.  ``side`` is the injured knee;
    the API calls it ``injured_side``, and either name is accepted."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)

    height_m: Annotated[float, Field(gt=1.0, lt=2.5, description="standing height")]
    mass_kg: Annotated[float, Field(gt=20.0, lt=300.0)]
    sex: Literal["female", "male", "other"] | None = None  # recorded, not used by the model
    birth_year: Annotated[int, Field(ge=1900, le=2100)] | None = None
    side: Literal["left", "right"] = Field(alias="injured_side", description="the injured knee")


class PatientIn(Patient):
    """A patient record: the engine's Patient with a pseudonymous code; no name is needed
    (nor wanted), and birth year and sex are required here."""

    code: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._-]+$",
                               description="pseudonymous code: letters, digits, . _ -")]
    sex: Literal["female", "male", "other"]
    birth_year: Annotated[int, Field(ge=1900, le=2100)]


class MriLengths(FiniteInput):
    acl_length_mm: float | None = None
    pcl_length_mm: float | None = None
    mcl_length_mm: float | None = None
    lcl_length_mm: float | None = None

    @model_validator(mode="after")
    def _plausible(self):
        for name, (low, high) in MRI_LIMITS_MM.items():
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f"{name}: {value} mm lies outside {low:g}-{high:g} mm (Table 3.1 widened "
                                 "twofold); is it in mm?")
        return self


class LachmanPoint(FiniteInput):
    force_n: Annotated[float, Field(ge=0.0, le=MAX_FORCE_N)]
    anterior_translation_mm: Annotated[float, Field(ge=0.0, le=MAX_TRANSLATION_MM)]


class LachmanTest(FiniteInput):
    device: Literal["KT-1000", "KT-2000", "Rolimeter", "other", "unspecified"] = "unspecified"
    flexion_deg: Annotated[float, Field(ge=0.0, le=120.0)] = 25.0
    knee: Literal["injured", "contralateral"] = "injured"
    date: Date | None = None
    points: list[LachmanPoint] = Field(min_length=MIN_LACHMAN_POINTS, max_length=MAX_POINTS)

    @field_validator("points")
    @classmethod
    def _forces_increase(cls, points):
        _increasing([p.force_n for p in points], "forces", "N")
        return points


def _increasing(loads: list[float], what: str, unit: str) -> None:
    for i, (a, b) in enumerate(zip(loads, loads[1:], strict=False), start=1):
        if b <= a:
            raise ValueError(f"{what} must increase: point {i} has {b:g} {unit} after {a:g} {unit}")


def _problems(err: ValidationError) -> list[str]:
    return [f"{'.'.join(str(p) for p in e['loc']) or '(file)'}: {e['msg']}" for e in err.errors()]


def _validated(schema, data, origin: str):
    try:
        return schema.model_validate(data)
    except ValidationError as err:
        raise ModelFileError(origin, _problems(err)) from None


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise ModelFileError(str(path), ["file not found"]) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ModelFileError(str(path), [f"not JSON ({err})"]) from None


def _lachman_csv(path: Path) -> list[dict]:
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise ModelFileError(str(path), ["not a text file (CSV or JSON expected)"]) from None
    reader = csv.DictReader(io.StringIO(text))
    header = tuple(h.strip() for h in reader.fieldnames or ())
    unknown = [h for h in header if h not in CSV_COLUMNS]
    missing = [c for c in CSV_COLUMNS if c not in header]
    if unknown or missing:
        what = [f"unknown column {h!r}" for h in unknown] + [f"missing column {c!r}" for c in missing]
        raise ModelFileError(str(path), [f"header: {w} (expected {','.join(CSV_COLUMNS)})" for w in what])
    points = []
    for row_number, row in enumerate(reader, start=2):
        point = {}
        for key, value in row.items():
            try:
                point[key.strip()] = float(value)
            except (TypeError, ValueError):
                raise ModelFileError(str(path), [f"line {row_number}: {key.strip()}: {value!r} is not a "
                                                 "number"]) from None
        points.append(point)
    return points


def read_lachman(path: str | Path, knee: str = "injured") -> LachmanTest:
    """A Lachman test from a CSV file (header ``force_n,anterior_translation_mm``; the
    test is then taken at 25 deg on an unspecified device) or a JSON file in the schema."""
    path = Path(path)
    if not path.exists():
        raise ModelFileError(str(path), ["file not found"])
    if path.suffix.lower() == ".json":
        data = _read_json(path)
        if isinstance(data, dict):
            data.setdefault("knee", knee)
    elif path.suffix.lower() == ".csv":
        data = {"knee": knee, "points": _lachman_csv(path)}
    else:
        raise ModelFileError(str(path), [f"file type {path.suffix or '(none)'!r}: give a .csv or .json file"])
    test = _validated(LachmanTest, data, str(path))
    if test.knee != knee:
        raise ModelFileError(str(path), [f"knee: the file says {test.knee!r} where {knee!r} is expected"])
    return test


def read_json_as(schema, path: str | Path):
    """A JSON file validated against a schema; a ModelFileError names each bad field."""
    return _validated(schema, _read_json(Path(path)), str(path))


def read_patient(path: str | Path) -> Patient:
    return read_json_as(Patient, path)


def read_mri(path: str | Path) -> MriLengths:
    return read_json_as(MriLengths, path)


# --- The whole examination (both knees, every stress test) --------------------------

MAX_MOMENT_NM = 50.0  # far above any instrumented device (varus-valgus 10-15 N m, rotation 5 N m)
MAX_ROTATION_DEG = 45.0  # beyond any knee's varus-valgus or rotational laxity
# The measurement noise the fit assumes per reading (one standard deviation), by device:
# an arthrometer's repeatability is of the order of 0.3 mm with the instrument's own force
# gauge (the value the single-Lachman fit has always used), a manual-force device's
# (Rolimeter) about 0.5 mm; rotations measured by an instrumented device or navigation
# about 1 deg.  These are assumptions of this service, not a published calibration.
DEVICE_NOISE = {"mm": {"KT-1000": 0.3, "KT-2000": 0.3, "Rolimeter": 0.5, "other": 0.3, "unspecified": 0.3},
                "deg": {"instrumented": 1.0, "navigation": 1.0, "other": 1.0, "unspecified": 1.0}}


class PosteriorPoint(FiniteInput):
    force_n: Annotated[float, Field(ge=0.0, le=MAX_FORCE_N)]
    posterior_translation_mm: Annotated[float, Field(ge=0.0, le=MAX_TRANSLATION_MM)]


class MomentPoint(FiniteInput):
    moment_nm: Annotated[float, Field(ge=0.0, le=MAX_MOMENT_NM)]
    rotation_deg: Annotated[float, Field(ge=0.0, le=MAX_ROTATION_DEG,
                                         description="in the test's own sense: valgus opening for a valgus test")]


class _ExamTest(FiniteInput):
    """What every test of the examination has; each kind's schema adds its points
    (``_exam_test``)."""

    knee: Literal["injured", "contralateral"]
    date: Date | None = None

    @property
    def protocol(self) -> StressTest:
        return TESTS[self.kind]

    @field_validator("points", check_fields=False)
    @classmethod
    def _loads_increase(cls, points):
        field = "moment_nm" if isinstance(points[0], MomentPoint) else "force_n"
        _increasing([getattr(p, field) for p in points], "loads", "N m" if field == "moment_nm" else "N")
        return points

    @property
    def levels(self) -> tuple[float, ...]:
        return tuple(getattr(p, self.protocol.magnitude_field) for p in self.points)

    @property
    def readings(self) -> tuple[float, ...]:
        return tuple(getattr(p, self.protocol.reading) for p in self.points)

    @property
    def noise(self) -> float:
        """The assumed noise of one reading, in its unit (mm or deg)."""
        return DEVICE_NOISE[self.protocol.unit][self.device]


POINTS = {"anterior_translation_mm": LachmanPoint, "posterior_translation_mm": PosteriorPoint,
          "rotation_deg": MomentPoint}


def _exam_test(test: StressTest):
    """The schema of one kind of test (``protocols.stress.TESTS``): its points' fields, its
    devices and its usual flexion.  A Lachman needs as many points as ``LachmanTest`` (one
    test, whichever way it is entered); the others two (unloaded and loaded)."""
    devices = Literal[tuple(DEVICE_NOISE[test.unit])]
    return type(f"{''.join(w.title() for w in test.kind.split('_'))}ExamTest", (_ExamTest,), {
        "__annotations__": {"kind": Literal[test.kind], "device": devices,
                            "flexion_deg": Annotated[float, Field(ge=0.0, le=120.0)],
                            "points": list[POINTS[test.reading]]},
        "device": "unspecified", "flexion_deg": test.flexion_deg,
        "points": Field(min_length=MIN_LACHMAN_POINTS if test.kind == "lachman" else 2, max_length=MAX_POINTS),
        "__module__": __name__})


EXAM_TEST_SCHEMAS = {kind: _exam_test(test) for kind, test in TESTS.items()}
ExamTest = Annotated[Union[tuple(EXAM_TEST_SCHEMAS.values())], Field(discriminator="kind")]  # noqa: UP007


class Examination(FiniteInput):
    """Everything a clinician measured: the patient, MRI lengths and the stress tests of
    both knees.  The injured knee's Lachman or anterior drawer is required: it is what a
    reconstruction must restore, and what the calibration's dynamic check re-runs."""

    patient: Patient
    mri: MriLengths | None = None
    tests: list[ExamTest] = Field(min_length=1, max_length=40)

    @model_validator(mode="after")
    def _an_injured_anterior_test(self):
        if not any(t.knee == "injured" and t.protocol.pulls_anterior for t in self.tests):
            raise ValueError("tests: give the injured knee's Lachman or anterior drawer (what the reconstruction "
                             "must restore)")
        return self

    @classmethod
    def of_lachman(cls, patient: Patient, injured: LachmanTest, contralateral: LachmanTest | None = None,
                   mri: MriLengths | None = None) -> Examination:
        """The examination made of one or two Lachman tests (the older inputs)."""
        tests = [t.model_dump(exclude={"date"}) | {"kind": "lachman"} for t in (injured, contralateral) if t]
        return cls(patient=patient, mri=mri, tests=tests)


def without_kind_tag(loc) -> list:
    """A field path without the union's tag (``tests.2.points.1.moment_nm``, not
    ``tests.2.valgus_stress.points...``; ``body.points``, not ``body.lachman.points``): the
    kind is the test's own field."""
    loc = list(loc)
    for i in range(1, len(loc)):
        if loc[i] in TESTS and (loc[i - 1] == "body" or (isinstance(loc[i - 1], int) and "tests" in loc[:i])):
            return loc[:i] + loc[i + 1:]
    return loc


def _exam_problems(err: ValidationError) -> list[str]:
    return [f"{'.'.join(str(p) for p in without_kind_tag(e['loc'])) or '(file)'}: {e['msg']}" for e in err.errors()]


def read_exam(path: str | Path) -> Examination:
    """An examination file (JSON); a ModelFileError names each bad field."""
    try:
        return Examination.model_validate(_read_json(Path(path)))
    except ValidationError as err:
        raise ModelFileError(str(path), _exam_problems(err)) from None
