"""The recommendation under the calibration's uncertainty: the plan repeated on knees drawn
from the calibrated knee's posterior (its model file's ``provenance.posterior``), and per
candidate how often it ranks first, the spread of its rank and of its laxity.

Each sample draws the injured knee's fitted parameters (its bundles', and its meniscal
horns' modulus where the knee has them) from its posterior.  Where
the intact twin was fitted with it (a contralateral test: one joint fit of both knees),
one draw from the twin's joint posterior gives both knees their shared bundles and the
twin its ACL, so the two stay one patient's; a twin without a posterior (the
personalised generic knee) is the same in every sample.  A
candidate that cannot be simulated in a sample ranks last there and has no laxity; a drawn
knee that cannot be simulated at all (it gives way in passive flexion) is drawn again.
Percentiles are the 5th and 95th over the samples.
"""

from __future__ import annotations

import numpy as np

from ..knee.errors import ConvergenceError
from ..knee.model import KneeModel, meniscus_modulus_mpa, with_bundle_parameters, with_meniscus_modulus
from ..knee.schema import MAX_REFERENCE_STRAIN, MENISCUS_PARAMETER
from ..parallel import Cancelled
from . import plan
from .candidates import PlanOptions
from .result import PlanResult, Uncertainty

INTERVAL_PERCENTILES = (5.0, 95.0)
CLEARLY_BEST = 0.5  # below this top p_best, no candidate is clearly best


def _posterior(model: KneeModel):
    provenance = model.spec.provenance
    return None if provenance is None else provenance.posterior


def _draw(model: KneeModel, rng: np.random.Generator) -> dict[str, float]:
    """Each fitted parameter (``posterior.parameters``' names) drawn from ``model``'s
    posterior: stiffnesses and the horns' modulus log-normally, reference strains normally."""
    posterior = _posterior(model)
    mean = np.array([_value(model, name) for name in posterior.parameters])
    logged = np.array([not name.endswith(".reference_strain") for name in posterior.parameters])
    mean[logged] = np.log(mean[logged])
    values = rng.multivariate_normal(mean, np.asarray(posterior.covariance), method="cholesky")
    values[logged] = np.exp(values[logged])
    values[~logged] = np.clip(values[~logged], -MAX_REFERENCE_STRAIN, MAX_REFERENCE_STRAIN)
    return dict(zip(posterior.parameters, values.tolist(), strict=True))


def _value(model: KneeModel, name: str) -> float:
    """A fitted parameter's value in ``model`` (a posterior's mean)."""
    if name == MENISCUS_PARAMETER:
        return meniscus_modulus_mpa(model)
    bundle, field = name.split(".")
    i = model.bundles.names.index(bundle)
    return float(model.bundles.stiffness[i] if field == "stiffness_n" else model.reference_strain[i])


def _with(model: KneeModel, drawn: dict[str, float]) -> KneeModel:
    names = [n for n in model.bundles.names if f"{n}.stiffness_n" in drawn]
    model = with_bundle_parameters(model, names, np.array([drawn[f"{n}.stiffness_n"] for n in names]),
                                   np.array([drawn[f"{n}.reference_strain"] for n in names]))
    horn = drawn.get(MENISCUS_PARAMETER)
    return model if horn is None else with_meniscus_modulus(model, horn)


def sample_knees(injured: KneeModel, intact: KneeModel, rng: np.random.Generator) -> tuple[KneeModel, KneeModel]:
    """The two knees drawn from the calibration's posterior (themselves where it has none)."""
    own, twin = _posterior(injured), _posterior(intact)
    if twin is not None and own is not None and set(own.parameters) <= set(twin.parameters):
        drawn = _draw(intact, rng)  # the joint fit of both knees: one draw for both
        return _with(injured, drawn), _with(intact, drawn)
    return (injured if own is None else _with(injured, _draw(injured, rng)),
            intact if twin is None else _with(intact, _draw(intact, rng)))


MAX_REDRAWS = 3  # per sample: knees that give way are outside what the calibration can mean


def _planned_draw(injured: KneeModel, intact: KneeModel, options: PlanOptions, workers, rng) -> tuple[PlanResult, int]:
    """The plan on one draw of the two knees that stands, and how many draws gave way
    before it (a knee with no passive flexion path: the posterior's Gaussian reaches
    parameter sets no knee has, and the samples are of the posterior among knees that stand)."""
    attempt = 0
    while True:
        try:
            return plan(*sample_knees(injured, intact, rng), options, workers), attempt
        except ConvergenceError as err:
            if attempt == MAX_REDRAWS:
                raise ConvergenceError(f"{MAX_REDRAWS + 1} knees drawn in a row from the calibration's posterior gave "
                                       f"way ({err}): its uncertainty is too wide to plan over") from err
            attempt += 1


def plan_under_uncertainty(injured: KneeModel, intact: KneeModel, options: PlanOptions | None = None,
                           samples: int = 32, seed: int = 0, workers: int | None = None, progress=None,
                           cancel=None, gait=None) -> PlanResult:
    """The plan on the calibrated knees, each candidate with ``p_best``, ``rank_interval``
    and ``laxity_interval_mm`` over ``samples`` posterior draws, and ``uncertainty``; the
    walking trial's ``gait`` loads measure the nominal plan's gait column (the draws rank
    by strain error, which gait does not enter)."""
    if samples < 2:
        raise ValueError("uncertainty: give at least 2 samples")
    nominal = plan(injured, intact, options, workers, gait=gait)
    rng = np.random.default_rng(seed)
    ids = [c.id for c in nominal.candidates]
    ranks = np.full((samples, len(ids)), len(ids), dtype=int)  # a candidate not simulated ranks last
    laxity = np.full((samples, len(ids)), np.nan)
    column = {cid: j for j, cid in enumerate(ids)}
    redrawn = 0
    for s in range(samples):
        if cancel is not None and cancel():
            raise Cancelled(f"cancelled with {samples - s} of {samples} samples unfinished")
        drawn, gave_way = _planned_draw(injured, intact, nominal.options, workers, rng)
        redrawn += gave_way
        # ranked among the nominal plan's candidates, so that exactly one is first in each sample
        for rank, e in enumerate((e for e in drawn.candidates if e.id in column), start=1):
            ranks[s, column[e.id]] = rank
            laxity[s, column[e.id]] = e.lachman.difference_from_intact_mm
        if progress is not None:
            progress((s + 1) / samples, f"{s + 1} of {samples} posterior samples planned")
    low, high = INTERVAL_PERCENTILES
    for j, e in enumerate(nominal.candidates):
        e.p_best = float(np.mean(ranks[:, j] == 1))
        e.rank_interval = [int(np.percentile(ranks[:, j], low)), int(np.ceil(np.percentile(ranks[:, j], high)))]
        finite = laxity[np.isfinite(laxity[:, j]), j]
        e.laxity_interval_mm = ([float(np.percentile(finite, low)), float(np.percentile(finite, high))]
                                if finite.size else None)
    top = max(nominal.candidates, key=lambda e: e.p_best)
    clearly = top.p_best >= CLEARLY_BEST
    method = ("posterior samples of the calibrated knee" + ("" if injured.spec.provenance and
              injured.spec.provenance.posterior else " (it has no posterior: every sample is the same knee)")
              + (f"; {redrawn} drawn knees gave way in passive flexion and were drawn again" if redrawn else ""))
    nominal.uncertainty = Uncertainty(
        samples=samples, method=method, clearly_best=clearly,
        summary=(f"{top.id} ranks first in {top.p_best * 100:.0f} % of {samples} knees drawn from the calibration's "
                 "uncertainty" + ("." if clearly else "; no candidate is clearly best: read the ranking as a "
                                  "shortlist, not a single answer.")))
    return nominal
