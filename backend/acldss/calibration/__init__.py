"""Patient calibration (dissertation section 3.3.1, extended to the whole examination):
the generic knee personalised, then fitted to every stress test of both knees at once.
Both knees are one patient's and share every bundle but the injured knee's torn ACL,
whose parameters are fitted to the other knee's tests where there are any; the intact
twin (the knee with its ACL) is planning's reference."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib.metadata import version

import numpy as np
from pydantic import BaseModel

from ..knee.model import KneeModel, acl_deficient, compile_model, meniscus_modulus_mpa
from ..knee.names import ACL
from ..knee.schema import KneeSpec, Posterior, Provenance
from ..protocols.lachman import lachman
from .fit import FitProblem, FitResult, Measurement, fit
from .inputs import Examination, LachmanTest, MriLengths, Patient
from .personalise import personalise

DYNAMIC_AGREEMENT_MM = 0.2  # static and dynamic solvers agree within 0.1 mm on the generic knee


class BundleFit(BaseModel):
    stiffness_n: float
    reference_strain: float
    spread: dict[str, float]  # per parameter: the range the near-optimal starts cover (0-1 of its search range)


class MeniscusFit(BaseModel):
    """The meniscal horns' fitted Young's modulus (one for all horns, shared by both knees)."""

    youngs_modulus_mpa: float
    spread: float  # the range the near-optimal starts cover (0-1 of its search range)


class FitPoint(BaseModel):
    force_n: float
    measured_mm: float
    fitted_mm: float
    residual_mm: float


class TestPoint(BaseModel):
    load: float  # N, or N m for a moment
    measured: float  # mm or deg
    fitted: float
    residual: float


class TestFit(BaseModel):
    """One test of the examination at the optimum."""

    kind: str
    knee: str
    flexion_deg: float
    unit: str  # of its readings: mm or deg
    noise: float  # assumed of one reading, same unit
    rms: float
    points: list[TestPoint]


class PosteriorParameter(BaseModel):
    mean: float
    sd: float


class PosteriorSummary(BaseModel):
    method: str
    parameters: dict[str, PosteriorParameter]  # "bundle.stiffness_n" (N) or "bundle.reference_strain"


class FitSummary(BaseModel):
    """One fit of bundle parameters to the examination; ``points`` are the injured knee's
    Lachman (or anterior drawer), the test the fit has always been read by."""

    rms_mm: float  # over every translation test
    objective_mm2: float
    starts: int
    near_optimal: int
    evaluations: int
    failed_evaluations: int
    elapsed_s: float
    stopped: list[str]
    flexion_deg: float
    parameters: dict[str, BundleFit]
    unidentifiable: list[str]  # "bundle.parameter" the tests cannot pin down
    points: list[FitPoint]
    rms_deg: float | None = None  # over the rotation tests, where there are any
    identifiable: list[str] = []
    tests: list[TestFit] = []
    posterior: PosteriorSummary | None = None
    meniscus: MeniscusFit | None = None  # where the knee has meniscal horns


class GenericTwin(BaseModel):
    """The intact twin when no contralateral test was given: not fitted."""

    fitted: bool = False
    acl: str = "native: personalised generic ACL (Table 3.2 stiffness and reference strain; MRI length where given)"
    secondary_restraints: str = "personalised generic (no contralateral test)"


class FittedTwin(BaseModel):
    """The intact twin fitted with the injured knee, to the other knee's tests."""

    fitted: bool = True
    acl: str = "fitted to the contralateral knee's tests, jointly with the injured knee"
    secondary_restraints: str = "shared with the injured knee (one patient's fit)"
    rms_mm: float | None
    rms_deg: float | None
    parameters: dict[str, BundleFit]  # the ACL's bundles


class DynamicCheck(BaseModel):
    max_difference_mm: float
    agrees: bool
    dynamic_mm: list[float]


class CalibrationSummary(FitSummary):
    """The fit, its dynamic re-check and the intact twin."""

    dynamic_check: DynamicCheck
    intact_twin: FittedTwin | GenericTwin
    models: dict[str, str] | None = None  # content hashes, where the service stored the knees


@dataclass
class Calibration:
    injured: KneeSpec  # the patient's knee as it is: ACL torn (removed), other bundles fitted
    intact_twin: KneeSpec  # the same knee with a native ACL: planning's reference
    fit: FitResult
    dynamic_check: DynamicCheck

    def summary(self) -> CalibrationSummary:
        result = self.fit
        twin = GenericTwin()
        if result.problem.acl_bundles:
            tests = [i for i, m in enumerate(result.problem.tests) if m.knee == "contralateral"]
            twin = FittedTwin(rms_mm=result.rms(tests, "mm"), rms_deg=result.rms(tests, "deg"),
                              parameters=_bundle_fits(result, result.problem.acl_bundles))
        return CalibrationSummary(**dict(_fit_summary(result)), dynamic_check=self.dynamic_check, intact_twin=twin)


def _bundle_fits(result: FitResult, bundles: tuple[str, ...]) -> dict[str, BundleFit]:
    p = result.problem
    spread, total = result.spreads(), len(p.fitted_bundles)
    index = {b: i for i, b in enumerate(p.fitted_bundles)}
    return {name: BundleFit(**values, spread={"stiffness": float(spread[index[name]]),
                                              "reference_strain": float(spread[total + index[name]])})
            for name, values in result.parameters(bundles).items()}


def _fit_summary(result: FitResult) -> FitSummary:
    p = result.problem
    primary = result.primary()
    test = p.tests[primary]
    tests = [TestFit(kind=m.kind, knee=m.knee, flexion_deg=m.flexion_deg, unit=m.test.unit, noise=m.noise,
                     rms=result.rms([i], m.test.unit),
                     points=[TestPoint(load=x, measured=y, fitted=float(f), residual=float(f - y))
                             for x, y, f in zip(m.levels, m.measured, result.fitted[i], strict=True)])
             for i, m in enumerate(p.tests)]
    return FitSummary(
        rms_mm=result.rms_mm, objective_mm2=result.best.objective, starts=len(result.starts),
        near_optimal=len(result.near_optimal), evaluations=result.evaluations,
        failed_evaluations=sum(s.failures for s in result.starts), elapsed_s=result.elapsed_s,
        stopped=sorted({s.stop for s in result.starts}), flexion_deg=test.flexion_deg,
        parameters=_bundle_fits(result, p.bundles), unidentifiable=result.unidentifiable(),
        points=[FitPoint(force_n=f, measured_mm=m, fitted_mm=float(x), residual_mm=float(x - m))
                for f, m, x in zip(test.levels, test.measured, result.fitted[primary], strict=True)],
        rms_deg=result.rms_deg, identifiable=result.identifiable(), tests=tests,
        posterior=PosteriorSummary(method=result.posterior().method, parameters=result.posterior_summary()),
        meniscus=None if not p.meniscus else MeniscusFit(youngs_modulus_mpa=result.meniscus_modulus_mpa,
                                                         spread=float(result.spreads()[-1])))


def _measurements(exam: Examination) -> tuple[Measurement, ...]:
    return tuple(Measurement(t.kind, t.knee, t.flexion_deg, t.levels, t.readings, t.noise) for t in exam.tests)


def inputs_hash(exam: Examination) -> str:
    data = exam.model_dump(mode="json", exclude_none=True)
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _dynamic_check(knee: KneeModel, test: Measurement, fitted: np.ndarray) -> DynamicCheck:
    """The optimum re-run with the forward-dynamics solver (settle, ramp, hold each level)
    in the injured knee's Lachman or anterior drawer."""
    translations = np.array(lachman(knee, test.flexion_deg, list(test.levels), solver="dynamic").translations_mm())
    difference = float(np.max(np.abs(translations - fitted)))
    return DynamicCheck(max_difference_mm=difference, agrees=difference <= DYNAMIC_AGREEMENT_MM,
                        dynamic_mm=translations.tolist())


def _with_provenance(spec: KneeSpec, generic: KneeSpec, digest: str, result: FitResult, label: str,
                     posterior: Posterior | None) -> KneeSpec:
    kinds = ", ".join(sorted({m.kind for m in result.problem.tests}))
    provenance = Provenance(
        acldss_version=version("acldss"), created=datetime.now(UTC).isoformat(timespec="seconds"),
        generic_model_hash=compile_model(generic).content_hash, inputs_hash=digest,
        solver=f"trust-region least squares on exact sensitivities, {len(result.starts)} starts, quasi-static {kinds}",
        objective_mm2=result.best.objective, rms_mm=result.rms_mm, posterior=posterior)
    return spec.model_copy(update={"provenance": provenance, "name": f"{spec.name}; {label}"})


def calibrate(generic: KneeSpec, patient: Patient, injured: LachmanTest, contralateral: LachmanTest | None = None,
              mri: MriLengths | None = None, **options) -> Calibration:
    """The calibration from one or two Lachman tests: the examination they make."""
    if injured.knee != "injured":
        raise ValueError("injured.knee: the required test is the injured knee's")
    if contralateral is not None and contralateral.knee != "contralateral":
        raise ValueError("contralateral.knee: must be 'contralateral'")
    return calibrate_exam(generic, Examination.of_lachman(patient, injured, contralateral, mri), **options)


def calibrate_exam(generic: KneeSpec, exam: Examination, starts: int = 8, seed: int = 0, workers: int | None = None,
                   progress=None, cancel=None, time_limit_s: float = 60.0) -> Calibration:
    """Fit the personalised knee to every test of ``exam`` at once (and its meniscal horns'
    modulus, where it has them).  Without a test of the other knee, the intact twin is the
    personalised generic knee (its horns too): a lax injured knee's
    fitted secondary restraints (stretched after the injury) would make the reference lax
    too, and nothing measures them on a healthy knee."""
    personal = compile_model(personalise(generic, exam.patient, exam.mri))
    deficient = acl_deficient(personal)
    tests = _measurements(exam)
    both = any(m.knee == "contralateral" for m in tests)
    problem = FitProblem(deficient, deficient.bundles.names, tests, intact=personal if both else None,
                         acl_bundles=ACL if both else (), meniscus=meniscus_modulus_mpa(deficient) is not None,
                         time_limit_s=time_limit_s)
    result = fit(problem, starts, seed, workers, progress, cancel)
    result.check_in_range()
    knees = result.fitted_knees()
    primary = result.primary()
    check = _dynamic_check(knees["injured"], tests[primary], result.fitted[primary])
    digest = inputs_hash(exam)
    injured_spec = _with_provenance(knees["injured"].spec, generic, digest, result, "calibrated, ACL-deficient",
                                    result.posterior("injured"))
    # a twin without a fit of its own (the personalised generic knee) has no posterior
    twin_spec = _with_provenance(knees.get("contralateral", personal).spec, generic, digest, result, "intact twin",
                                 result.posterior("contralateral") if both else None)
    if progress is not None:
        progress(1.0, "calibration done")
    return Calibration(injured_spec, twin_spec, result, check)
