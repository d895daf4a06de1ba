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
from ..knee.model import (
    KneeModel,
    acl_deficient,
    bundle_indices,
    meniscus_modulus_mpa,
    with_bundle_parameters,
    with_meniscus_modulus,
    without,
)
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
# The prior on each group's offset (an assumption): the shape model's reference strains differ
# by up to 0.2 between the strands of one group (ACLam: -0.14 to -0.05; PCLal: -0.10 to +0.03),
# so a group's own uncertainty is taken as half that; a group no row constrains keeps them.
PRIOR_SD = 0.1
OFFSET_BOUNDS = (-0.25, 0.15)
STEP = 0.005  # strain: the finite-difference step of the fit's Jacobian
# A reading the knee cannot give (it gives way under the load) counts this many SDs off.
GAVE_WAY_SDS = 10.0
STATES = {"intact": lambda knee: knee, "acl_deficient": acl_deficient,
          "acl_am_bundle_deficient": lambda knee: without(knee, "aACL"),
          "acl_pl_bundle_deficient": lambda knee: without(knee, "pACL")}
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


def tested_knee(knee: KneeModel, row: Row) -> KneeModel:
    """The knee as ``row`` tested it: a cadaver's without tone, a living one's with its
    relaxed tone, cut as the row's state says."""
    return STATES[row.state](knee if row.subjects == "in_vivo" else without_tone(knee))


def predict(knee: KneeModel, row: Row, guess=None, tested: dict | None = None) -> Prediction:
    """The knee's reading for ``row``; ``tested`` keeps the knees already made for rows of the
    same subjects and state (recompiling one for every row is most of a fast row's cost)."""
    tested = {} if tested is None else tested
    key = (row.subjects, row.state)
    if key not in tested:
        tested[key] = tested_knee(knee, row)
    model = tested[key]
    load_at, levels = _load(model, row)
    try:
        q0, poses = loaded_poses(model, row.flexion_deg, levels, load_at, guess)
    except ConvergenceError:
        return Prediction(None, None)
    return Prediction(_reading(model, row, q0, poses[-1]), (q0, poses))


def with_offsets(knee: KneeModel, offsets: dict[str, float]) -> KneeModel:
    """The knee with each named group's reference strains moved by its offset."""
    chosen = [b for b in knee.spec.ligaments if (b.group or b.name) in offsets]
    return with_bundle_parameters(knee, [b.name for b in chosen], [b.stiffness_n for b in chosen],
                                  [b.reference_strain + offsets[b.group or b.name] for b in chosen])


@dataclass(frozen=True)
class Parameter:
    """One free parameter: its name, the prior's SD about zero, the fit's bounds and
    finite-difference step (all in the parameter's own unit)."""

    name: str
    prior_sd: float
    bounds: tuple[float, float]
    step: float

    @property
    def meniscal(self) -> bool:
        return self.name == MENISCUS


MENISCUS = "meniscal modulus"
# The meniscal modulus is fitted as ln(E / E_file): a wedge on an elastic foundation stands in
# for a meniscus' hoop tension, so its modulus is an effective one, known to within an order
# of magnitude (FE models take 20-150 MPa; models/knee/reference/menisci): the prior's SD is
# ln 10 and the bounds two decades either way.
MENISCUS_PARAMETER = Parameter(MENISCUS, float(np.log(10.0)), (float(np.log(0.01)), float(np.log(100.0))), 0.05)


def group_parameter(group: str) -> Parameter:
    """A ligament group's reference-strain offset."""
    return Parameter(group, PRIOR_SD, OFFSET_BOUNDS, STEP)


def with_parameters(knee: KneeModel, parameters: list[Parameter], values) -> KneeModel:
    """The knee with the parameters set: offsets on their groups, the meniscal modulus scaled."""
    offsets = {p.name: float(v) for p, v in zip(parameters, values, strict=True) if not p.meniscal}
    knee = with_offsets(knee, offsets)
    for p, v in zip(parameters, values, strict=True):
        if p.meniscal:
            knee = with_meniscus_modulus(knee, meniscus_modulus_mpa(knee) * float(np.exp(v)))
    return knee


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
    values: dict[str, float]  # each parameter's fitted value (offsets in strain, the modulus as ln E/E_file)
    knee: KneeModel  # the knee with them
    fitted: list[RowResult]
    held_out: list[RowResult]
    cost_evaluations: int


def _results(knee: KneeModel, rows: list[Row]) -> list[RowResult]:
    tested: dict = {}
    return [RowResult(row, predict(knee, row, tested=tested).value, *row_sd(row)) for row in rows]


def identify(knee: KneeModel, fitted: list[Row], held_out: list[Row], parameters: list[Parameter],
             max_evaluations: int = 40, log=None) -> Identification:
    """The parameters' values that fit ``fitted`` best (weighted least squares with their
    priors), and both row sets' errors on the fitted knee; ``log`` (a callable) is told each
    evaluation's parameters and cost, for a fit that runs for minutes."""
    refused = [(row, why) for row in fitted + held_out if (why := simulable(row))]
    if refused:
        row, why = refused[0]
        raise ValueError(f"{row.file}:{row.line}: cannot be simulated: {why}")
    guesses: dict[int, tuple] = {}
    sds = np.array([row_sd(row)[0] for row in fitted])
    priors = np.array([p.prior_sd for p in parameters])
    lower, upper = (np.array(b) for b in zip(*(p.bounds for p in parameters), strict=True))

    def residuals(x):
        model, tested = with_parameters(knee, parameters, x), {}
        values = []
        for i, row in enumerate(fitted):
            p = predict(model, row, guesses.get(i), tested)
            if p.guess is not None:
                guesses[i] = p.guess
            values.append(row.mean + GAVE_WAY_SDS * sds[i] if p.value is None else p.value)
        return np.concatenate([(np.array(values) - [r.mean for r in fitted]) / sds, np.asarray(x) / priors])

    last: dict[bytes, np.ndarray] = {}

    def cost(x):
        last.clear()
        last[np.asarray(x).tobytes()] = r = residuals(x)
        if log is not None:
            log(f"cost {0.5 * float(r @ r):.3f} at " + ", ".join(f"{p.name} {v:+.4f}" for p, v in zip(parameters, x,
                                                                                                 strict=True)))
        return r

    def jacobian(x):
        """Forward differences of steps large against the equilibrium's tolerance (scipy's
        own, about 1e-8, fall inside it and read as a zero gradient)."""
        r = last.get(np.asarray(x).tobytes())
        r = residuals(x) if r is None else r
        columns = []
        for j, parameter in enumerate(parameters):
            step = np.zeros(len(x))
            step[j] = parameter.step if x[j] + parameter.step <= upper[j] else -parameter.step
            columns.append((residuals(x + step) - r) / step[j])
        return np.column_stack(columns)

    solution = least_squares(cost, np.zeros(len(parameters)), jac=jacobian, bounds=(lower, upper), x_scale=priors,
                             max_nfev=max_evaluations)
    model = with_parameters(knee, parameters, solution.x)
    return Identification({p.name: float(v) for p, v in zip(parameters, solution.x, strict=True)}, model,
                          _results(model, fitted), _results(model, held_out), int(solution.nfev))


def held_out(row: Row) -> bool:
    """The rows the fit never sees: Gabriel 2004's in-situ bundle forces (a quantity no fitted
    row measures) and the in-vivo rotation of the ACL-deficient knee (Moewis 2016: what cutting
    the ACL adds to internal rotation, which the fit is not told). Whole studies and whole
    states are held out, since Lagae 2020's states are cut in sequence in the same knees."""
    return row.file == "gabriel2004.csv" or (row.subjects == "in_vivo" and row.state == "acl_deficient")


def knee_parameters(knee: KneeModel) -> list[Parameter]:
    """What a measured knee leaves free: each ligament group's offset, and the meniscal
    modulus where it has menisci."""
    groups = sorted({b.group or b.name for b in knee.spec.ligaments})
    menisci = knee.contact.meniscal is not None and bool(np.any(knee.contact.meniscal))
    return [group_parameter(g) for g in groups] + ([MENISCUS_PARAMETER] if menisci else [])
