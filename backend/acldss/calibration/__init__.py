"""Patient calibration (dissertation section 3.3.1): the generic knee personalised, its
remaining bundles fitted to the injured knee's Lachman test with the ACL removed, and an
intact twin for planning to compare against."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib.metadata import version

import numpy as np
from pydantic import BaseModel

from ..knee.model import KneeModel, acl_deficient, compile_model, with_bundle_parameters
from ..knee.names import ACL
from ..knee.schema import KneeSpec, Posterior, Provenance
from ..protocols.lachman import lachman
from .fit import FitProblem, FitResult, fit
from .inputs import LachmanTest, MriLengths, Patient
from .personalise import personalise

DYNAMIC_AGREEMENT_MM = 0.2  # static and dynamic solvers agree within 0.1 mm on the generic knee


class BundleFit(BaseModel):
    stiffness_n: float
    reference_strain: float
    spread: dict[str, float]  # per parameter: the range the near-optimal starts cover (0-1 of its search range)


class FitPoint(BaseModel):
    force_n: float
    measured_mm: float
    fitted_mm: float
    residual_mm: float


class FitSummary(BaseModel):
    """One fit of bundle parameters to one Lachman test."""

    rms_mm: float
    objective_mm2: float
    starts: int
    near_optimal: int
    evaluations: int
    failed_evaluations: int
    elapsed_s: float
    stopped: list[str]
    flexion_deg: float
    parameters: dict[str, BundleFit]
    unidentifiable: list[str]  # "bundle.parameter" the test cannot pin down
    points: list[FitPoint]


class GenericTwin(BaseModel):
    """The intact twin when no contralateral test was given: not fitted."""

    fitted: bool = False
    acl: str = "native: personalised generic ACL (Table 3.2 stiffness and reference strain; MRI length where given)"
    secondary_restraints: str = "personalised generic (no contralateral test)"


class DynamicCheck(BaseModel):
    max_difference_mm: float
    agrees: bool
    dynamic_mm: list[float]


class CalibrationSummary(FitSummary):
    """The injured knee's fit, its dynamic re-check and the intact twin's fit."""

    dynamic_check: DynamicCheck
    intact_twin: FitSummary | GenericTwin
    models: dict[str, str] | None = None  # content hashes, where the service stored the knees


@dataclass
class Calibration:
    injured: KneeSpec  # the patient's knee as it is: ACL torn (removed), other bundles fitted
    intact_twin: KneeSpec  # the same knee with a native ACL: planning's reference
    fit: FitResult
    twin_fit: FitResult | None
    dynamic_check: DynamicCheck

    def summary(self) -> CalibrationSummary:
        twin = _fit_summary(self.twin_fit) if self.twin_fit is not None else GenericTwin()
        return CalibrationSummary(**dict(_fit_summary(self.fit)), dynamic_check=self.dynamic_check, intact_twin=twin)


def _fit_summary(result: FitResult) -> FitSummary:
    p = result.problem
    spread = result.spreads()
    n = len(p.bundles)
    parameters = {name: BundleFit(**values, spread={"stiffness": float(spread[i]),
                                                    "reference_strain": float(spread[n + i])})
                  for i, (name, values) in enumerate(result.parameters().items())}
    return FitSummary(
        rms_mm=result.rms_mm, objective_mm2=result.best.objective, starts=len(result.starts),
        near_optimal=len(result.near_optimal), evaluations=result.evaluations,
        failed_evaluations=sum(s.failures for s in result.starts), elapsed_s=result.elapsed_s,
        stopped=sorted({s.stop for s in result.starts}), flexion_deg=p.flexion_deg, parameters=parameters,
        unidentifiable=result.unidentifiable(),
        points=[FitPoint(force_n=f, measured_mm=m, fitted_mm=float(x), residual_mm=float(x - m))
                for f, m, x in zip(p.forces_n, p.measured_mm, result.fitted_mm, strict=True)])


def _problem(model: KneeModel, bundles, test: LachmanTest, **limits) -> FitProblem:
    return FitProblem(model, tuple(bundles), test.flexion_deg, tuple(pt.force_n for pt in test.points),
                      tuple(pt.anterior_translation_mm for pt in test.points), **limits)


def inputs_hash(patient: Patient, mri: MriLengths | None, injured: LachmanTest,
                contralateral: LachmanTest | None) -> str:
    data = {"patient": patient.model_dump(mode="json"), "mri": mri.model_dump(mode="json") if mri else None,
            "injured": injured.model_dump(mode="json"),
            "contralateral": contralateral.model_dump(mode="json") if contralateral else None}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def _dynamic_check(knee: KneeModel, test: LachmanTest, fitted_mm: np.ndarray) -> DynamicCheck:
    """The optimum re-run with the forward-dynamics solver (settle, ramp, hold each level)."""
    forces = [pt.force_n for pt in test.points]
    translations = np.array(lachman(knee, test.flexion_deg, forces, solver="dynamic").translations_mm())
    difference = float(np.max(np.abs(translations - fitted_mm)))
    return DynamicCheck(max_difference_mm=difference, agrees=difference <= DYNAMIC_AGREEMENT_MM,
                        dynamic_mm=translations.tolist())


def _with_provenance(spec: KneeSpec, generic: KneeSpec, digest: str, result: FitResult, label: str,
                     posterior: Posterior | None) -> KneeSpec:
    provenance = Provenance(
        acldss_version=version("acldss"), created=datetime.now(UTC).isoformat(timespec="seconds"),
        generic_model_hash=compile_model(generic).content_hash, inputs_hash=digest,
        solver=f"trust-region least squares on exact sensitivities, {len(result.starts)} starts, quasi-static Lachman",
        objective_mm2=result.best.objective, rms_mm=result.rms_mm, posterior=posterior)
    return spec.model_copy(update={"provenance": provenance, "name": f"{spec.name}; {label}"})


def calibrate(generic: KneeSpec, patient: Patient, injured: LachmanTest, contralateral: LachmanTest | None = None,
              mri: MriLengths | None = None, starts: int = 8, seed: int = 0, workers: int | None = None,
              progress=None, cancel=None, time_limit_s: float = 60.0) -> Calibration:
    if injured.knee != "injured":
        raise ValueError("injured.knee: the required test is the injured knee's")
    if contralateral is not None and contralateral.knee != "contralateral":
        raise ValueError("contralateral.knee: must be 'contralateral'")
    personal = compile_model(personalise(generic, patient, mri))
    deficient = acl_deficient(personal)
    share = 0.8 if contralateral is not None else 1.0

    def scaled(offset, width):
        return None if progress is None else (lambda f, m: progress(offset + width * f, m))

    result = fit(_problem(deficient, deficient.bundles.names, injured, time_limit_s=time_limit_s), starts, seed,
                 workers, scaled(0.0, share), cancel)
    result.check_in_range()
    fitted = result.fitted_knee()
    check = _dynamic_check(fitted, injured, result.fitted_mm)
    # The intact twin: with a contralateral test, the patient's own knee (fitted secondary
    # restraints) with its ACL fitted to that test; without one, the personalised generic
    # knee, since a lax injured knee's fitted secondary restraints (stretched after the
    # injury) would make the reference lax too.
    twin, twin_result = personal, None
    if contralateral is not None:
        k, strain = result.problem.parameters(result.best.u)
        own = with_bundle_parameters(personal, result.problem.bundles, k, strain)
        twin_result = fit(_problem(own, ACL, contralateral, time_limit_s=time_limit_s), starts, seed, workers,
                          scaled(share, 1.0 - share), cancel)
        twin_result.check_in_range()
        twin = twin_result.fitted_knee()
    digest = inputs_hash(patient, mri, injured, contralateral)
    injured_spec = _with_provenance(fitted.spec, generic, digest, result, "calibrated, ACL-deficient", result.posterior())
    # a twin without its own fit (the personalised generic knee) has no posterior of its own
    twin_spec = _with_provenance(twin.spec, generic, digest, twin_result or result, "intact twin",
                                 twin_result.posterior() if twin_result is not None else None)
    if progress is not None:
        progress(1.0, "calibration done")
    return Calibration(injured_spec, twin_spec, result, twin_result, check)
