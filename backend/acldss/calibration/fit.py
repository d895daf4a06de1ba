"""Fitting bundle parameters to the examination (dissertation eq. 3.7, summed over every
test of both knees), from several starts.

Each parameter is searched in the unit interval: stiffness log-uniformly over 0.5-2 x its
value in the personalised knee (Table 3.2, scaled), reference strain linearly over
-0.40...0.15 (a box that holds every bundle of the generic knee, whose strains run from
-0.25 to +0.06, with room on both sides), and where the knee has meniscal horns their one
Young's modulus log-uniformly over 0.25-4 x the model's.  scipy's bounded trust-region least squares
('trf') minimises eq. 3.7, the sum of squared differences between the simulated
(quasi-static) and measured readings of every test, each weighted by its device's assumed
noise (``Measurement.weight``: residuals in units of a KT-1000's 0.3 mm, so a Lachman-only
fit's objective is in mm^2 as before), with the residuals' exact Jacobian (each test's
sensitivities at the equilibria each evaluation solves, ``sensitivity.py``), from
the starting knee and from scrambled-Sobol points (spread over the box, so that the
starts do not all fall into the prior's basin), each start in its own process.  A
simulation that does not converge scores a penalty and the search moves away from it.

Prior: a Lachman curve at one flexion angle cannot tell the bundles apart (many
parameter sets fit within the measurement noise, with different ligaments doing the
work), so eq. 3.7 alone has no unique minimum.  The objective adds a weak prior that
each search coordinate lies near the personalised knee's (Table 3.2) value, with a
standard deviation of 0.25 of its range, weighed against an assumed measurement noise of
0.3 mm (the order of an arthrometer's repeatability):

    J(u) = sum_i (delta_m,i - delta_e,i)^2 + (0.3 mm / 0.25)^2 sum_j (u_j - u_j,prior)^2

Where the data are silent a parameter stays at its prior; where they speak, they win.
eq. 3.7's value is reported on its own.  With tests of the other knee, the ACL's two
bundles are fitted too, on that knee alone; every other bundle is one set of parameters
shared by both knees (``FitProblem``).

Identifiability: from the curvature of J at the optimum (the Laplace approximation of
the posterior, with the curve's exact sensitivities), each parameter's
standard deviation; a parameter is flagged unidentifiable unless two standard deviations
fit within 15 % of its value (stiffness) or 15 % of the strain range, and unless the
near-optimal starts (within 10 % of the best objective) agree on it as closely.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import qmc

from ..knee.equilibrium import ConvergenceError
from ..knee.model import KneeModel, meniscus_modulus_mpa, with_bundle_parameters, with_meniscus_modulus
from ..knee.schema import MENISCUS_PARAMETER, Posterior
from ..parallel import Cancelled, process_context
from ..protocols.flexion import flexion_poses
from ..protocols.lachman import anterior_translation_mm, lachman_poses
from ..protocols.stress import TESTS, StressTest, stress_poses
from .sensitivity import curve_sensitivities

STRAIN_RANGE = (-0.40, 0.15)
STIFFNESS_FACTORS = (0.5, 2.0)
PENALTY_MM = 40.0  # a non-converged level counts as missing the reading by the whole scale
NEAR_OPTIMAL = 1.10
NOISE_MM = 0.3
PRIOR_SD = 0.25  # of each unit search range
PRIOR_WEIGHT = (NOISE_MM / PRIOR_SD) ** 2  # mm^2 per unit^2
# 15 % of a stiffness, or of the strain range, in unit search coordinates
TOLERANCE_K = np.log(1.15) / np.log(STIFFNESS_FACTORS[1] / STIFFNESS_FACTORS[0])
TOLERANCE_STRAIN = 0.15
# the meniscal horn's modulus: log-uniform over 0.25-4 x the model's (its elastic-foundation
# stiffness is a lumped assumption, so the range is wide), identified within 15 % like a stiffness
MENISCUS_FACTORS = (0.25, 4.0)
TOLERANCE_MENISCUS = np.log(1.15) / np.log(MENISCUS_FACTORS[1] / MENISCUS_FACTORS[0])


MAX_RMS_MM = 0.5  # a fit worse than this does not represent the patient (the arthrometer's noise is ~0.3 mm)
ON_BOUND_U = 1e-3  # a search coordinate this close to its bound: the data asked for more than the range
RANGE_FORCE_N = 134.0  # the laxity range is stated at the KT-1000's maximum manual force


class CalibrationCancelled(Cancelled):
    """The fit was cancelled between model evaluations."""


class LaxityOutOfRange(ConvergenceError):
    """The knee model cannot represent the measured laxity: the fit is refused, not reported."""


@dataclass(frozen=True)
class Measurement:
    """One test of the examination as the fit reads it: its readings at its load levels,
    and the noise assumed of one reading (its unit: mm or deg)."""

    kind: str
    knee: str  # "injured" or "contralateral"
    flexion_deg: float
    levels: tuple[float, ...]
    measured: tuple[float, ...]
    noise: float = NOISE_MM

    @property
    def test(self) -> StressTest:
        return TESTS[self.kind]

    @property
    def weight(self) -> float:
        """Residuals are compared in units of the reference noise (a KT-1000's 0.3 mm), so
        the single-Lachman objective stays in mm^2: the residual times NOISE_MM / noise."""
        return NOISE_MM / self.noise


@dataclass(frozen=True)
class FitProblem:
    """What one fit needs; picklable, so each start's process gets its own copy.

    Both knees are one patient's: ``model`` is the injured knee (no ACL), whose ``bundles``
    are fitted and shared with the other knee; ``intact``, where a contralateral test is
    given, is the same knee with its ACL, whose ``acl_bundles`` are fitted on it alone.
    With ``meniscus``, the meniscal horns' Young's modulus is fitted too, shared by both
    knees like every secondary restraint: after ACL section the condyle climbs the medial
    horn, whose stiffness (an elastic foundation's lumped modulus) nothing measures.
    Search coordinates: every fitted bundle's stiffness (``bundles`` then ``acl_bundles``),
    then their reference strains, then the horn's modulus."""

    model: KneeModel
    bundles: tuple[str, ...]
    tests: tuple[Measurement, ...]
    intact: KneeModel | None = None
    acl_bundles: tuple[str, ...] = ()
    meniscus: bool = False
    max_evaluations: int = 400
    time_limit_s: float = 60.0

    @classmethod
    def lachman(cls, model: KneeModel, bundles, flexion_deg: float, forces_n, measured_mm, **limits) -> FitProblem:
        """One injured-knee Lachman curve (eq. 3.7 as the dissertation states it)."""
        test = Measurement("lachman", "injured", flexion_deg, tuple(forces_n), tuple(measured_mm))
        return cls(model, tuple(bundles), (test,), **limits)

    @property
    def fitted_bundles(self) -> tuple[str, ...]:
        return self.bundles + self.acl_bundles

    @property
    def n_parameters(self) -> int:
        return 2 * len(self.fitted_bundles) + int(self.meniscus)

    @property
    def names(self) -> list[str]:
        horn = [MENISCUS_PARAMETER] if self.meniscus else []
        return ([f"{b}.stiffness_n" for b in self.fitted_bundles] + [f"{b}.reference_strain" for b in self.fitted_bundles]
                + horn)

    def columns(self, knee: str) -> np.ndarray:
        """The search coordinates a test of ``knee`` depends on (the injured knee has no ACL)."""
        n, total = len(self.bundles), len(self.fitted_bundles)
        if knee == "contralateral":
            return np.arange(self.n_parameters)
        return np.concatenate([np.arange(n), total + np.arange(n), 2 * total + np.arange(int(self.meniscus))])

    def centre(self) -> tuple[np.ndarray, np.ndarray]:
        own = [self.model.bundles.names.index(n) for n in self.bundles]
        k, strain = self.model.bundles.stiffness[own], self.model.reference_strain[own]
        if self.acl_bundles:
            acl = [self.intact.bundles.names.index(n) for n in self.acl_bundles]
            k = np.concatenate([k, self.intact.bundles.stiffness[acl]])
            strain = np.concatenate([strain, self.intact.reference_strain[acl]])
        return k, strain

    def parameters(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stiffness (N) and reference strain of unit-interval search coordinates."""
        n = len(self.fitted_bundles)
        k0, _ = self.centre()
        low, high = STIFFNESS_FACTORS
        k = k0 * low * (high / low) ** u[:n]
        strain = STRAIN_RANGE[0] + (STRAIN_RANGE[1] - STRAIN_RANGE[0]) * u[n:2 * n]
        return k, strain

    def meniscus_modulus(self, u: np.ndarray) -> float | None:
        """The horns' Young's modulus (MPa) of the search coordinates, where it is fitted."""
        if not self.meniscus:
            return None
        low, high = MENISCUS_FACTORS
        return float(meniscus_modulus_mpa(self.model) * low * (high / low) ** u[-1])

    def coordinates(self, k: np.ndarray, strain: np.ndarray, meniscus_mpa: float | None = None) -> np.ndarray:
        k0, _ = self.centre()
        low, high = STIFFNESS_FACTORS
        uk = np.log(k / (k0 * low)) / np.log(high / low)
        us = (strain - STRAIN_RANGE[0]) / (STRAIN_RANGE[1] - STRAIN_RANGE[0])
        u = [uk, us]
        if self.meniscus:
            low, high = MENISCUS_FACTORS
            e0 = meniscus_modulus_mpa(self.model)
            u.append([np.log((meniscus_mpa or e0) / (e0 * low)) / np.log(high / low)])
        return np.clip(np.concatenate(u), 0.0, 1.0)

    def parameter_rates(self, u: np.ndarray) -> np.ndarray:
        """d(stiffness_n, reference_strain, horn modulus)/du: the search coordinates'
        chain-rule factors."""
        n = len(self.fitted_bundles)
        k, _ = self.parameters(u)
        low, high = STIFFNESS_FACTORS
        rates = [k * np.log(high / low), np.full(n, STRAIN_RANGE[1] - STRAIN_RANGE[0])]
        if self.meniscus:
            low, high = MENISCUS_FACTORS
            rates.append([self.meniscus_modulus(u) * np.log(high / low)])
        return np.concatenate(rates)

    def log_scales(self) -> np.ndarray:
        """d(ln stiffness, reference strain, ln horn modulus)/du: the posterior's units."""
        total = len(self.fitted_bundles)
        low, high = STIFFNESS_FACTORS
        scales = [np.full(total, np.log(high / low)), np.full(total, STRAIN_RANGE[1] - STRAIN_RANGE[0])]
        if self.meniscus:
            low, high = MENISCUS_FACTORS
            scales.append([np.log(high / low)])
        return np.concatenate(scales)

    def knees(self, u: np.ndarray) -> dict[str, KneeModel]:
        """The injured knee and, where a contralateral test is given, the other knee."""
        k, strain = self.parameters(u)
        n = len(self.bundles)
        horn = self.meniscus_modulus(u)
        knees = {"injured": with_bundle_parameters(self.model, self.bundles, k[:n], strain[:n])}
        if self.intact is not None:
            knees["contralateral"] = with_bundle_parameters(self.intact, self.fitted_bundles, k, strain)
        if horn is not None:
            knees = {name: with_meniscus_modulus(knee, horn) for name, knee in knees.items()}
        return knees

    def knee(self, u: np.ndarray) -> KneeModel:
        return self.knees(u)["injured"]

    @property
    def prior(self) -> np.ndarray:
        return self.coordinates(*self.centre())

    def tolerances(self) -> np.ndarray:
        n = len(self.fitted_bundles)
        return np.concatenate([np.full(n, TOLERANCE_K), np.full(n, TOLERANCE_STRAIN),
                               np.full(int(self.meniscus), TOLERANCE_MENISCUS)])


class ExamSimulator:
    """Every test's simulated readings at its load levels, each test's solves started from
    the last knee's poses (consecutive parameter sets of a search lie close together)."""

    def __init__(self, problem: FitProblem):
        self.problem = problem
        self.guesses: list = [None] * len(problem.tests)
        self.evaluations = 0
        self.failures = 0
        self._last: tuple | None = None  # (u, knees) of the last evaluation where every test converged

    def curves(self, u: np.ndarray) -> list[np.ndarray] | None:
        """Each test's simulated readings, or None where any test's knee gives way."""
        p = self.problem
        self.evaluations += 1
        knees = p.knees(u)
        curves = []
        for i, m in enumerate(p.tests):
            knee = knees[m.knee]
            try:
                q0, poses = stress_poses(knee, m.test, m.flexion_deg, list(m.levels), self.guesses[i])
            except ConvergenceError:
                self.failures += 1
                self._last = None
                return None
            self.guesses[i] = (q0, poses)
            curves.append(np.array([m.test.read(knee, q0, q) for q in poses]))
        self._last = (np.array(u, dtype=float), knees)
        return curves

    def residual(self, u: np.ndarray) -> np.ndarray:
        """Weighted misfits of every reading, in reference millimetres (``Measurement.weight``)."""
        curves = self.curves(u)
        tests = self.problem.tests
        if curves is None:
            return np.full(sum(len(m.measured) for m in tests), PENALTY_MM)
        return np.concatenate([(c - np.array(m.measured)) * m.weight for c, m in zip(curves, tests, strict=True)])

    def jacobian(self, u: np.ndarray) -> np.ndarray:
        """d(weighted residuals)/du (readings x parameters), from the equilibria of the last
        call (``sensitivity.curve_sensitivities``); zero where that call did not converge."""
        p = self.problem
        rows = sum(len(m.measured) for m in p.tests)
        if self._last is None or not np.array_equal(self._last[0], u):
            self.curves(u)
        if self._last is None:
            return np.zeros((rows, p.n_parameters))
        knees, rates = self._last[1], p.parameter_rates(u)
        blocks = []
        for m, guess in zip(p.tests, self.guesses, strict=True):
            columns = p.columns(m.knee)
            bundles = p.bundles if m.knee == "injured" else p.fitted_bundles
            block = np.zeros((len(m.measured), p.n_parameters))
            block[:, columns] = curve_sensitivities(knees[m.knee], bundles, m.test, m.levels, *guess,
                                                    meniscus=p.meniscus) * m.weight
            blocks.append(block * rates[None, :])
        return np.vstack(blocks)


@dataclass
class StartResult:
    u0: np.ndarray
    u: np.ndarray
    objective: float  # with the prior term
    evaluations: int
    failures: int
    stop: str


# State of a worker process: its cancel flag and shared evaluation counter.
_worker: dict = {}


def _init_worker(cancel, counter):
    _worker["cancel"], _worker["counter"] = cancel, counter


class _Stopped(Exception):
    """Raised out of the search's residual when the fit is cancelled or out of time."""


def run_start(problem: FitProblem, u0: np.ndarray) -> StartResult:
    """One bounded trust-region least-squares search from ``u0`` (in a worker process, or
    here), on the residuals (simulated - measured, and the prior's sqrt(weight) (u - prior))
    with their exact Jacobian: the curve's sensitivities at the equilibria just solved."""
    simulator = ExamSimulator(problem)
    cancel, counter = _worker.get("cancel"), _worker.get("counter")
    best = {"f": np.inf, "u": np.array(u0, dtype=float)}
    prior, root = problem.prior, np.sqrt(PRIOR_WEIGHT)
    # the clock starts after the first evaluation: on a fresh machine that one compiles the
    # engine's kernels (a minute on a loaded 2-core machine), which is not the search's time
    deadline = np.inf

    def residuals(u):
        nonlocal deadline
        if cancel is not None and cancel.is_set():
            raise _Stopped("cancelled")
        if time.perf_counter() > deadline:
            raise _Stopped("time limit")
        r = np.concatenate([simulator.residual(u), root * (u - prior)])
        deadline = min(deadline, time.perf_counter() + problem.time_limit_s)
        if counter is not None:
            with counter.get_lock():
                counter.value += 1
        f = float(r @ r)
        if f < best["f"]:
            best["f"], best["u"] = f, np.array(u)
        return r

    def jacobian(u):
        return np.vstack([simulator.jacobian(u), root * np.eye(problem.n_parameters)])

    try:
        found = least_squares(residuals, np.clip(np.array(u0, dtype=float), 0.0, 1.0), jac=jacobian,
                              bounds=(0.0, 1.0), method="trf", ftol=1e-6, xtol=1e-5, gtol=1e-8,
                              max_nfev=problem.max_evaluations)
        stop = "evaluation limit" if found.status == 0 else "converged"
    except _Stopped as why:
        stop = str(why)
    return StartResult(np.array(u0), best["u"], best["f"], simulator.evaluations, simulator.failures, stop)


def start_points(problem: FitProblem, starts: int, seed: int) -> np.ndarray:
    """The starting knee first, then scrambled Sobol points of the unit cube."""
    first = problem.coordinates(*problem.centre())
    if starts <= 1:
        return first[None]
    power = int(np.ceil(np.log2(starts - 1)))  # Sobol points come balanced in powers of two
    sobol = qmc.Sobol(problem.n_parameters, scramble=True, seed=seed).random_base2(power)[: starts - 1]
    return np.vstack([first, sobol])


@dataclass
class FitResult:
    problem: FitProblem
    starts: list[StartResult]
    elapsed_s: float
    best: StartResult = field(init=False)
    fitted: list[np.ndarray] = field(init=False)  # per test, its simulated readings at the optimum

    def __post_init__(self):
        """The best start whose knee holds every test simulated afresh (from each test's
        unloaded pose, by load continuation): a search's warm-started solve can land on a
        pose past a limit point that the test itself never reaches; and whose knees hold the
        plans' passive sweep (``FLEXION_CHECK_DEG`` to extension: a very lax fit can match
        the tests yet leave no rotational restraint, and no plan could simulate it).  A
        start that fits within MAX_RMS_MM off the search's bounds is preferred to a better
        objective on a bound: the two are local optima of one search, and only the first
        represents the patient (``check_in_range``)."""
        finished = sorted((s for s in self.starts if np.isfinite(s.objective)), key=lambda s: s.objective)
        if not finished:
            raise LaxityOutOfRange("laxity outside the model's range (no start of the fit gave a knee that holds "
                                   "these tests)")
        held, gave_way = None, None
        for start in finished:
            curves = ExamSimulator(self.problem).curves(start.u)
            if curves is None:
                continue
            if (gave_way := _gives_way_in_flexion(self.problem.knees(start.u))) is not None:
                continue
            held = held or (start, curves)
            if not _bound_names(self.problem, start.u) and _weighted_rms(self.problem, curves) <= MAX_RMS_MM:
                self.best, self.fitted = start, curves
                return
        if held is None:
            raise LaxityOutOfRange(f"laxity outside the model's range ({gave_way})" if gave_way
                                   else self._gives_way(finished[0]))
        self.best, self.fitted = held

    def _gives_way(self, start: StartResult) -> str:
        """The refusal of a fit whose every start's knee gives way along a test: the search's
        own misfit (its warm-started solves held), and how far the knee gets at 134 N."""
        p = self.problem
        misfit = start.objective - PRIOR_WEIGHT * float(np.sum((start.u - p.prior) ** 2))
        rms = np.sqrt(max(misfit, 0.0) / sum(len(m.measured) for m in p.tests))
        test = p.tests[self.primary()]
        reach = _translation_at(p.knee(start.u), test.flexion_deg, RANGE_FORCE_N)
        said = "gives way before" if reach is None else f"reaches at most {reach:.1f} mm at"
        return (f"laxity outside the model's range (fit RMS {rms:.2f} mm; the knee {said} {RANGE_FORCE_N:g} N; "
                "the best fit's knee has no stable pose along every test)")

    def rms(self, tests, unit: str) -> float | None:
        """The RMS misfit over the readings of those ``tests`` (indices) read in ``unit``."""
        misfits = [self.fitted[i] - np.array(self.problem.tests[i].measured) for i in tests
                   if self.problem.tests[i].test.unit == unit]
        return float(np.sqrt(np.mean(np.concatenate(misfits) ** 2))) if misfits else None

    @property
    def rms_mm(self) -> float | None:
        """Over every translation test's readings."""
        return self.rms(range(len(self.fitted)), "mm")

    @property
    def rms_deg(self) -> float | None:
        """Over every rotation test's readings."""
        return self.rms(range(len(self.fitted)), "deg")

    @property
    def weighted_rms(self) -> float:
        """Over every reading, in reference millimetres (``Measurement.weight``)."""
        return _weighted_rms(self.problem, self.fitted)

    def _weighted_misfits(self) -> np.ndarray:
        return _weighted_misfits(self.problem, self.fitted)

    @property
    def near_optimal(self) -> list[StartResult]:
        return [s for s in self.starts if s.objective <= NEAR_OPTIMAL * self.best.objective + 1e-12]

    @property
    def evaluations(self) -> int:
        return sum(s.evaluations for s in self.starts)

    @property
    def eq_3_7_mm2(self) -> float:
        """Eq. 3.7 at the optimum (summed over the tests, each weighted by its noise): the
        squared misfit alone, without the prior."""
        return float(np.sum(self._weighted_misfits() ** 2))

    def spreads(self) -> np.ndarray:
        """Per search coordinate: the range covered by the near-optimal starts (0-1)."""
        us = np.array([s.u for s in self.near_optimal])
        return us.max(axis=0) - us.min(axis=0)

    def standard_deviations(self) -> np.ndarray:
        """Per search coordinate: the Laplace posterior's standard deviation (0-1 units)."""
        return np.sqrt(np.diag(self.covariance))

    def posterior(self, knee: str = "injured") -> Posterior:
        """The Laplace posterior of ``knee``'s fitted parameters in the model file's terms:
        over (ln stiffness, reference strain), whose search coordinates are linear in them.
        The injured knee's is the marginal of the joint one over its own bundles."""
        p = self.problem
        scale = p.log_scales()
        covariance = scale[:, None] * self.covariance * scale[None, :]
        index = p.columns(knee)
        return Posterior(method=POSTERIOR_METHOD, parameters=[p.names[i] for i in index],
                         covariance=covariance[np.ix_(index, index)].tolist())

    def posterior_summary(self) -> dict[str, dict[str, float]]:
        """Per parameter its posterior mean (the optimum) and standard deviation, in its own
        unit (a stiffness's from its log-normal spread, to first order)."""
        p = self.problem
        k, strain = p.parameters(self.best.u)
        total = len(p.fitted_bundles)
        sd = np.sqrt(np.diag(self.posterior("contralateral" if p.acl_bundles else "injured").covariance))
        out = {}
        for i, b in enumerate(p.fitted_bundles):
            out[f"{b}.stiffness_n"] = {"mean": float(k[i]), "sd": float(k[i] * sd[i])}
            out[f"{b}.reference_strain"] = {"mean": float(strain[i]), "sd": float(sd[total + i])}
        if p.meniscus:
            horn = self.meniscus_modulus_mpa
            out[MENISCUS_PARAMETER] = {"mean": horn, "sd": float(horn * sd[2 * total])}
        return out

    @cached_property
    def covariance(self) -> np.ndarray:
        """The Laplace posterior's covariance over the search coordinates (0-1 units): the
        inverse of the misfit's Gauss-Newton Hessian (the tests' exact sensitivities, each
        reading weighted by its noise) plus the prior's."""
        p = self.problem
        jacobian = ExamSimulator(p).jacobian(self.best.u)
        hessian = jacobian.T @ jacobian / NOISE_MM ** 2 + np.eye(p.n_parameters) / PRIOR_SD ** 2
        return np.linalg.inv(hessian)

    def unidentifiable(self) -> list[str]:
        tolerance = self.problem.tolerances()
        flagged = (2.0 * self.standard_deviations() > tolerance) | (self.spreads() > tolerance)
        return [name for name, bad in zip(self.problem.names, flagged, strict=True) if bad]

    def identifiable(self) -> list[str]:
        flagged = set(self.unidentifiable())
        return [name for name in self.problem.names if name not in flagged]

    def parameters(self, bundles: tuple[str, ...] | None = None) -> dict[str, dict[str, float]]:
        p = self.problem
        k, strain = p.parameters(self.best.u)
        return {b: {"stiffness_n": float(k[i]), "reference_strain": float(strain[i])}
                for i, b in enumerate(p.fitted_bundles) if bundles is None or b in bundles}

    @property
    def meniscus_modulus_mpa(self) -> float | None:
        """The fitted horns' Young's modulus, where the fit had it as a parameter."""
        return self.problem.meniscus_modulus(self.best.u)

    def fitted_knees(self) -> dict[str, KneeModel]:
        return self.problem.knees(self.best.u)

    def fitted_knee(self) -> KneeModel:
        return self.problem.knee(self.best.u)

    @property
    def on_bound(self) -> list[str]:
        return _bound_names(self.problem, self.best.u)

    def primary(self) -> int:
        """The index of the injured knee's first Lachman or anterior drawer."""
        return next(i for i, m in enumerate(self.problem.tests)
                    if m.knee == "injured" and m.test.pulls_anterior)

    def check_in_range(self) -> None:
        """Raise LaxityOutOfRange unless the fit represents the measured tests: their RMS
        (in reference mm) within MAX_RMS_MM and no parameter on its bound.  The message gives
        the model's reach at 134 N in the injured knee's Lachman or drawer: the best fit's
        translation there, which is as lax (or, for a knee stiffer than the model, as stiff)
        as the search could make the knee, so a surgeon reads how far outside the patient lies."""
        bound = self.on_bound
        if self.weighted_rms <= MAX_RMS_MM and not bound:
            return
        i = self.primary()
        test = self.problem.tests[i]
        lax = test.measured[-1] >= self.fitted[i][-1]  # at the top of the curve, where the reach is read
        reach = _translation_at(self.fitted_knee(), test.flexion_deg, RANGE_FORCE_N)
        where = "at most" if lax else "at least"
        said = "cannot be simulated" if reach is None else f"{where} {reach:.1f} mm"
        rms = f"fit RMS {self.rms_mm:.2f} mm" + (f", {self.rms_deg:.2f} deg" if self.rms_deg is not None else "")
        raise LaxityOutOfRange(f"laxity outside the model's range ({rms}; the knee reaches {said} at "
                               f"{RANGE_FORCE_N:g} N)" + (f"; on the search bound: {', '.join(bound)}" if bound else ""))


FLEXION_CHECK_DEG = 90.0  # a plan's passive sweep runs from here to extension (planning.SWEEP_START_DEG)


def _gives_way_in_flexion(knees: dict[str, KneeModel]) -> str | None:
    """Why one of the knees cannot be flexed from FLEXION_CHECK_DEG to extension, or None."""
    for label, knee in knees.items():
        try:
            flexion_poses(knee, FLEXION_CHECK_DEG, 0.0, 1.0)
        except ConvergenceError as err:
            return f"the fitted {label} knee gives way in passive flexion: {err}"
    return None


def _weighted_misfits(problem: FitProblem, curves: list[np.ndarray]) -> np.ndarray:
    return np.concatenate([(c - np.array(m.measured)) * m.weight for c, m in zip(curves, problem.tests, strict=True)])


def _weighted_rms(problem: FitProblem, curves: list[np.ndarray]) -> float:
    return float(np.sqrt(np.mean(_weighted_misfits(problem, curves) ** 2)))


def _bound_names(problem: FitProblem, u: np.ndarray) -> list[str]:
    """The search coordinates of ``u`` that sit on their bounds."""
    return [name for name, x in zip(problem.names, u, strict=True) if x < ON_BOUND_U or x > 1.0 - ON_BOUND_U]


POSTERIOR_METHOD = ("Laplace at the optimum (eq. 3.7 summed over the tests with the prior; each reading weighted by "
                    "its device's assumed noise)")


def _translation_at(knee: KneeModel, flexion_deg: float, force_n: float) -> float | None:
    try:
        q0, poses = lachman_poses(knee, flexion_deg, [0.0, force_n], None)
    except ConvergenceError:
        return None
    return float(anterior_translation_mm(knee, q0, poses[-1]))


def fit(problem: FitProblem, starts: int = 8, seed: int = 0, workers: int | None = None, progress=None,
        cancel=None) -> FitResult:
    """Run the starts over ``workers`` processes (default: one per core, at most one per
    start).  ``progress(fraction, message)`` is called about five times a second;
    ``cancel()``, asked as often, stops every start at its next model evaluation when it
    returns true, and the fit raises CalibrationCancelled."""
    started = time.perf_counter()
    points = start_points(problem, starts, seed)
    workers = max(1, min(workers or multiprocessing.cpu_count(), len(points)))
    if workers == 1:
        return _fit_here(problem, points, progress, cancel, started)
    context = process_context()
    stop, counter = context.Event(), context.Value("q", 0)
    budget = len(points) * problem.max_evaluations
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                             initargs=(stop, counter)) as pool:
        futures = [pool.submit(run_start, problem, u0) for u0 in points]
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=0.2)
            if cancel is not None and cancel():
                stop.set()
            if progress is not None:
                finished = len(futures) - len(pending)
                progress(min(counter.value / budget, 0.99), f"{finished} of {len(futures)} starts done, "
                                                            f"{counter.value} knee simulations")
        results = [f.result() for f in futures]
    if stop.is_set():
        raise CalibrationCancelled("calibration cancelled")
    return FitResult(problem, results, time.perf_counter() - started)


class _Polled:
    """In-process stand-ins for the workers' stop flag and counter: the objective asks the
    caller's ``cancel()`` and reports ``progress`` at most five times a second."""

    def __init__(self, cancel, progress, budget):
        self.cancel, self.progress, self.budget = cancel, progress, budget
        self.value, self.stopped, self.last = 0, False, 0.0

    def is_set(self) -> bool:
        if time.perf_counter() - self.last >= 0.2:
            self.last = time.perf_counter()
            if self.progress is not None:
                self.progress(min(self.value / self.budget, 0.99), f"{self.value} knee simulations")
            self.stopped = self.stopped or bool(self.cancel is not None and self.cancel())
        return self.stopped

    def get_lock(self):
        return contextlib.nullcontext()


def _fit_here(problem, points, progress, cancel, started) -> FitResult:
    """The starts one after another in this process (a job worker's, which may not fork)."""
    polled = _Polled(cancel, progress, len(points) * problem.max_evaluations)
    _init_worker(polled, polled)
    try:
        results = []
        for u0 in points:
            results.append(run_start(problem, u0))
            if polled.stopped:
                raise CalibrationCancelled("calibration cancelled")
    finally:
        _worker.clear()
    return FitResult(problem, results, time.perf_counter() - started)
