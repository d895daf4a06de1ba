"""The generic knee's free parameters identified from the cadaver corpus, with part held out.

A measured knee's geometry, stiffnesses and attachments are the shape model's; what is left
free is how taut each ligament group is at the reference pose: one offset per surgeon's
group, added to every strand's reference strain in it (the strands' pattern within a group is
the shape model's). The offsets are fitted by weighted least squares to the corpus rows the
model can simulate (``models/knee/reference``), each residual the model's reading minus the
published mean over its SD, and the shape model's own strains as a prior (``PRIOR_SD``), so a
group the data do not see stays where the shape model put it. The held-out rows are never
seen by the fit; their errors, beside the fitted ones, say what the knee predicts.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
from scipy.optimize import least_squares

from ..knee.equilibrium import ConvergenceError
from ..knee.forces import evaluate
from ..knee.model import KneeModel, acl_deficient, bundle_indices, with_bundle_parameters
from .corpus import Row
from .pivot_shift import combined_load
from .plausibility import without_tone
from .poses import loaded_poses
from .stress import TESTS

# Where a row gives no SD (a bare mean, or a +/- of unstated type), its residual is weighted
# by one of these (an assumption, said with every such row): about the spread of the
# corpus's stated SDs for translations (Lagae 2020: 1.4-5.0 mm) and of the printed +/- for
# rotations (Moewis 2016: 1.4-4.0 deg); for in-situ forces, a quarter of Gabriel 2004's means.
ASSUMED_SD = {"mm": 2.5, "deg": 2.5, "N": 20.0}
# The prior on each group's offset: the shape model's reference strains are right to within
# about this (an assumption: Lenhart 2015's own calibration moved reference strains by up to
# 0.05), so a group no row constrains keeps them.
PRIOR_SD = 0.05
OFFSET_BOUNDS = (-0.25, 0.15)
STEP = 0.005  # strain: the finite-difference step of the fit's Jacobian
# A reading the knee cannot give (it gives way under the load) counts this many SDs off.
GAVE_WAY_SDS = 10.0
STATES = {"intact": lambda knee: knee, "acl_deficient": acl_deficient}
BUNDLE_FORCE = {"acl_am_bundle_force": "aACL", "acl_pl_bundle_force": "pACL"}
ROTATION_TESTS = {"internal_rotation": "internal_rotation", "external_rotation": "external_rotation"}


def simulable(row: Row) -> str | None:
    """Why the model cannot simulate ``row`` (None where it can)."""
    if row.state not in STATES:
        return f"state {row.state}: the knee has no such structure to cut"
    if row.flexion_deg is None:
        return "no flexion angle stated"
    if not row.load_value:
        return "no load magnitude stated (a manual or dynamic test)"
    if row.protocol == "anterior_drawer" and row.measure in ("anterior_translation", *BUNDLE_FORCE):
        return None
    if row.protocol in ROTATION_TESTS and row.measure == row.protocol:
        return None
    if row.protocol == "pivot_shift" and row.measure in BUNDLE_FORCE:
        return None
    return f"{row.protocol} read as {row.measure}: not a reading the model gives"


def row_sd(row: Row) -> tuple[float, bool]:
    """The row's SD, and whether it is assumed (``ASSUMED_SD``) rather than published."""
    return (row.sd, False) if row.sd else (ASSUMED_SD[row.unit], True)


def _load(knee: KneeModel, row: Row):
    """The row's load as a function of the level (0 to the row's full load)."""
    if row.protocol == "pivot_shift":
        valgus, internal = (float(v) for v in row.load_value.split("+"))
        return partial(combined_load, knee, valgus, internal), [0.0, 0.5, 1.0]
    test = TESTS["anterior_drawer" if row.protocol == "anterior_drawer" else ROTATION_TESTS[row.protocol]]
    full = float(row.load_value)
    return partial(test.load_at, knee), [0.0, full / 2.0, full]


def _reading(knee: KneeModel, row: Row, q0: np.ndarray, q: np.ndarray) -> float:
    if row.measure in BUNDLE_FORCE:
        return float(evaluate(knee, q[None]).tensions[0, bundle_indices(knee, BUNDLE_FORCE[row.measure])].sum())
    test = TESTS["anterior_drawer" if row.protocol == "anterior_drawer" else ROTATION_TESTS[row.protocol]]
    return test.read(knee, q0, q)


@dataclass
class Prediction:
    value: float | None  # None: the knee gave way under the row's load
    guess: tuple | None  # the poses found, to start the next nearby knee from


def predict(knee: KneeModel, row: Row, guess=None) -> Prediction:
    """The knee's reading for ``row`` (a cadaver row on the knee without tone, an in-vivo
    one with the knee's relaxed tone)."""
    model = STATES[row.state](knee if row.subjects == "in_vivo" else without_tone(knee))
    load_at, levels = _load(model, row)
    try:
        q0, poses = loaded_poses(model, row.flexion_deg, levels, load_at, guess)
    except ConvergenceError:
        return Prediction(None, None)
    return Prediction(_reading(model, row, q0, poses[-1]), (q0, poses))


def group_strains(knee: KneeModel) -> dict[str, np.ndarray]:
    """Each group's strands' reference strains (the prior the offsets move)."""
    groups: dict[str, list[float]] = {}
    for bundle in knee.spec.ligaments:
        groups.setdefault(bundle.group or bundle.name, []).append(bundle.reference_strain)
    return {group: np.array(strains) for group, strains in groups.items()}


def with_offsets(knee: KneeModel, offsets: dict[str, float]) -> KneeModel:
    """The knee with each named group's reference strains moved by its offset."""
    chosen = [b for b in knee.spec.ligaments if (b.group or b.name) in offsets]
    return with_bundle_parameters(knee, [b.name for b in chosen], [b.stiffness_n for b in chosen],
                                  [b.reference_strain + offsets[b.group or b.name] for b in chosen])


@dataclass
class RowResult:
    row: Row
    model: float | None
    sd: float
    sd_assumed: bool

    @property
    def error(self) -> float | None:
        return None if self.model is None else self.model - self.row.mean


@dataclass
class Identification:
    offsets: dict[str, float]
    fitted: list[RowResult]
    held_out: list[RowResult]
    cost_evaluations: int


def _results(knee: KneeModel, rows: list[Row]) -> list[RowResult]:
    return [RowResult(row, predict(knee, row).value, *row_sd(row)) for row in rows]


def identify(knee: KneeModel, fitted: list[Row], held_out: list[Row], groups: list[str],
             max_evaluations: int = 40) -> Identification:
    """The groups' offsets that fit ``fitted`` best (weighted least squares with the prior),
    and both row sets' errors on the fitted knee."""
    refused = [(row, why) for row in fitted + held_out if (why := simulable(row))]
    if refused:
        row, why = refused[0]
        raise ValueError(f"{row.file}:{row.line}: cannot be simulated: {why}")
    guesses: dict[int, tuple] = {}
    sds = np.array([row_sd(row)[0] for row in fitted])

    def residuals(x):
        model = with_offsets(knee, dict(zip(groups, x, strict=True)))
        values = []
        for i, row in enumerate(fitted):
            p = predict(model, row, guesses.get(i))
            if p.guess is not None:
                guesses[i] = p.guess
            values.append(row.mean + GAVE_WAY_SDS * sds[i] if p.value is None else p.value)
        return np.concatenate([(np.array(values) - [r.mean for r in fitted]) / sds, np.asarray(x) / PRIOR_SD])

    last: dict[bytes, np.ndarray] = {}

    def cost(x):
        last.clear()
        last[np.asarray(x).tobytes()] = r = residuals(x)
        return r

    def jacobian(x):
        """Forward differences of a step large against the equilibrium's tolerance (scipy's
        own steps, about 1e-8, fall inside it and read as a zero gradient)."""
        r = last.get(np.asarray(x).tobytes())
        r = residuals(x) if r is None else r
        columns = []
        for j in range(len(x)):
            step = np.zeros(len(x))
            step[j] = STEP if x[j] + STEP <= OFFSET_BOUNDS[1] else -STEP
            columns.append((residuals(x + step) - r) / step[j])
        return np.column_stack(columns)

    solution = least_squares(cost, np.zeros(len(groups)), jac=jacobian, bounds=OFFSET_BOUNDS, x_scale=PRIOR_SD,
                             max_nfev=max_evaluations)
    offsets = {g: float(v) for g, v in zip(groups, solution.x, strict=True)}
    model = with_offsets(knee, offsets)
    return Identification(offsets, _results(model, fitted), _results(model, held_out), int(solution.nfev))
