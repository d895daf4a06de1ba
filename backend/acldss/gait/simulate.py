"""Ligament and graft strain intervals over a gait cycle: the knee's quasi-static
equilibrium under the measured external load, for every muscle coordination that
reproduces the motion.

At each instant the knee's flexion is the trial's; its translations and adduction are
found by equilibrium (ligaments, contact and muscles against the external load, gravity
off: the load holds the shank's weight).  Muscle i adds c_i a_i + p_i of tension
(activation a_i, its force-length-limited active force c_i and passive force p_i: eq. 5.26
without the velocity term this model's muscles lack) along its length gradient, so holding
a prescribed coordinate is a linear equation in the activations, and the feasible
coordinations are the polytope {a in [0, 1]^m : A a = b} (``feasible``; eq. 5.25-5.28).

Two coordinates are prescribed, so the polytope has two rows:

- flexion, as measured: the muscles must supply the flexion moment the load and the
  passive structures leave;
- internal rotation, as the knee takes it under the least-effort coordination of the
  flexion moment.  Without this row a coordination such as one gastrocnemius alone turns
  this knee by 30 deg in swing, which is not the measured motion (the trial's knee turned
  by less than 5 deg); the trial's own rotation belongs to its subject's knee model and
  cannot be imposed on this one (the passive moment there is beyond the muscles in swing).

A ligament's strain is solved at every vertex of the polytope (and at hit-and-run samples,
if asked): its interval is their range.  The polytope is linearised at the central
coordination's pose; each coordination is corrected at its own pose until both rows hold
again (``Instant.balanced``), and one that still leaves more than ``HELD_NM`` unheld does
not reproduce the motion and is left out.  Coordinations left out or without an
equilibrium are counted, not hidden.
"""

from __future__ import annotations

import time

import numpy as np

from ..knee.equilibrium import ConvergenceError, follow_flexion, follow_load, solve, unloaded_pose
from ..knee.forces import ExternalLoad, Workspace, bundle_strains
from ..knee.kinematics import FLEXION
from ..knee.model import KneeModel, weightless, with_muscle_activation
from ..knee.muscles import tendon_force
from ..knee.stiffness import StiffnessWorkspace
from .feasible import Infeasible, Polytope
from .inverse_dynamics import KneeLoads
from .result import GaitPoint, GaitResult, KneeLoad, LigamentInterval, MuscleBounds

ROTATION = 5
PRESCRIBED = (FLEXION, ROTATION)
BALANCE_TOL_NM = 0.2  # a fifth of HELD_NM
HELD_NM = 1.0  # a coordination leaving more unheld does not reproduce the motion: not a member
BALANCE_ITERATIONS = 10


def engine_load(knee: KneeModel, force_n, moment_nm) -> ExternalLoad:
    """The clinical load (a right knee's senses) in the engine's tibia frame: a left knee is
    stored mirrored (z -> -z), under which a force's z and a moment's x and y turn."""
    fx, fy, fz = force_n
    flex, add, internal = moment_nm
    if knee.spec.side == "left":
        return ExternalLoad.wrench([fx, fy, -fz], [-add, -internal, -flex])
    return ExternalLoad.wrench([fx, fy, fz], [add, internal, -flex])


LENGTH_STEP = 1e-6  # rad, m


def _length_gradient(knee: KneeModel, q: np.ndarray) -> np.ndarray:
    """d(muscle length)/dq (M, 6) by central differences: the stiffness kernel's gradients
    are zero for a muscle without tension, which may yet be activated."""
    ws = Workspace(knee, 12)
    ws.q[:] = q
    for i in range(6):
        ws.q[2 * i, i] += LENGTH_STEP
        ws.q[2 * i + 1, i] -= LENGTH_STEP
    ws.evaluate(False, None)
    lengths = ws.lengths[:, knee.n_bundles:]
    return ((lengths[0::2] - lengths[1::2]) / (2.0 * LENGTH_STEP)).T


def _muscle_terms(knee: KneeModel, q: np.ndarray, load: ExternalLoad):
    """At ``q``: the generalised forces and stiffness (as the knee's activations pull), the
    generalised force per unit activation of each muscle (6, M), and the muscles' active
    capacity and passive force (N)."""
    ws = StiffnessWorkspace.of(knee)
    tau, jac = ws.evaluate(q, load)
    n, m = knee.n_bundles, knee.muscles
    lengths = ws.lengths[n:]
    passive = tendon_force(lengths, m.fmax, m.optimal_length, m.slack_length, m.pennation, 0.0)
    capacity = tendon_force(lengths, m.fmax, m.optimal_length, m.slack_length, m.pennation, 1.0) - passive
    per_activation = -(capacity[:, None] * _length_gradient(knee, q)).T  # a tension pulls down its length
    return tau.copy(), jac.copy(), per_activation, capacity, passive


def _free(rows) -> list[int]:
    return [i for i in range(6) if i not in rows]


def _holding(tau: np.ndarray, jac: np.ndarray, per_activation: np.ndarray, rows) -> np.ndarray:
    """d(generalised force on ``rows``)/d(activation) (len(rows), M) with the free
    coordinates in equilibrium throughout: a muscle's pull, less what the pose's response
    to it (its compression moving the condyles on the plateau) takes back."""
    rows, free = list(rows), _free(rows)
    response = np.linalg.solve(jac[np.ix_(free, free)], per_activation[free])
    return per_activation[rows] - jac[np.ix_(rows, free)] @ response


def balance(knee: KneeModel, q: np.ndarray, load: ExternalLoad,
            rows=PRESCRIBED) -> tuple[Polytope, np.ndarray, np.ndarray]:
    """Holding the ``rows`` coordinates, linearised at the equilibrium ``q`` of ``knee``'s
    activations, as a polytope in the activations; with each muscle's active capacity c
    and passive force p there (N)."""
    tau, jac, per_activation, capacity, passive = _muscle_terms(knee, q, load)
    A = _holding(tau, jac, per_activation, rows)
    ones = np.ones_like(capacity)
    return Polytope(A, A @ knee.muscles.activation - tau[list(rows)], 0.0 * ones, ones), capacity, passive


class Instant:
    """One instant's load and central pose, and the equilibria of its coordinations."""

    def __init__(self, knee: KneeModel, load: ExternalLoad, q: np.ndarray, rows=PRESCRIBED, settle: bool = False):
        self.knee, self.load, self.q, self.rows, self.settle = knee, load, q, rows, settle

    def _solve(self, activation: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, KneeModel]:
        """``settle``: where Newton stalls (a lax knee, near-singular), the damped dynamics
        settle it first (slow: for the central coordination, which must be found)."""
        variant = with_muscle_activation(self.knee, np.clip(activation, 0.0, 1.0))
        return solve(variant, q0, self.load, _free(self.rows), settle=self.settle), variant

    def _reach(self, activation: np.ndarray, depth: int = 4) -> tuple[np.ndarray, KneeModel]:
        """The equilibrium of ``activation`` from the central pose, by continuation in the
        activations from the centre's where one step is too far."""
        try:
            return self._solve(activation, self.q)
        except ConvergenceError:
            if depth == 0:
                raise
        halfway = 0.5 * (self.knee.muscles.activation + activation)
        q, variant = self._reach(halfway, depth - 1)
        return Instant(variant, self.load, q, self.rows, self.settle)._reach(activation, depth - 1)

    def balanced(self, activation: np.ndarray) -> tuple[np.ndarray, KneeModel]:
        """The equilibrium of a coordination corrected until it holds the prescribed
        coordinates at its own pose (the polytope is linearised at the central pose): Newton
        on the activations it has off their bounds, so that a vertex stays on its face, each
        step through the pose's response (``_holding``); where that cannot hold within the
        bounds, on all activations, by the least change (the nearest coordination that holds)."""
        a = np.clip(activation, 0.0, 1.0)
        q, variant = self._reach(a)
        for moving in (np.flatnonzero((a > 1e-9) & (a < 1.0 - 1e-9)), np.arange(a.size)):
            q, variant, a, held = self._correct(q, variant, a, moving)
            if held:
                break
        return q, variant

    def _correct(self, q, variant, a, moving):
        rows = list(self.rows)
        for _ in range(BALANCE_ITERATIONS if moving.size else 0):
            tau, jac, per_activation, _, _ = _muscle_terms(variant, q, self.load)
            gap = tau[rows]
            if np.all(np.abs(gap) < BALANCE_TOL_NM):
                return q, variant, a, True
            total = _holding(tau, jac, per_activation, rows)[:, moving]
            step = np.clip(a[moving] - np.linalg.lstsq(total, gap, rcond=None)[0], 0.0, 1.0) - a[moving]
            if np.max(np.abs(step)) < 1e-6:
                break
            a = a.copy()
            a[moving] += step
            q, variant = self._solve(a, q)
        return q, variant, a, False

    def read(self, variant: KneeModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Bundle strains, element tensions, and the largest prescribed moment left unheld (N m)."""
        ws = StiffnessWorkspace.of(variant)
        tau = ws.evaluate(q, self.load)[0]
        return (bundle_strains(variant, ws.lengths), ws.tensions.copy(),
                float(np.abs(tau[list(self.rows)]).max()))


def _first_pose(knee: KneeModel, flexion: float, load: ExternalLoad) -> np.ndarray:
    """The equilibrium at the first instant: the unloaded pose, then the load applied by
    continuation (the full load at once can be too far from the unloaded pose)."""
    q = unloaded_pose(knee, flexion)
    return follow_load(knee, q, lambda s: ExternalLoad(load.point, load.direction, s), 0.0, 1.0, min_step=1e-3)


def central(knee: KneeModel, load: ExternalLoad, q_start: np.ndarray, load_from=None) -> tuple[
        Instant, Polytope, np.ndarray, np.ndarray]:
    """The instant's central coordination (least effort for the flexion moment, rotation
    free), its pose, and the polytope there, with capacities and passive forces.  Rotation
    is held only where the muscles outnumber the rows: else no coordination is left to vary.
    Where the pose is not found from ``q_start`` at once, ``load_from(s)`` (the load moving
    from the previous instant's, s = 0, to this one's, s = 1) is followed to it."""
    try:
        q = solve(knee, q_start, load)
    except ConvergenceError:
        if load_from is None:
            raise
        q = follow_load(knee, q_start, load_from, 0.0, 1.0, min_step=1e-3)
    least = balance(knee, q, load, (FLEXION,))[0].least_effort()
    q, variant = Instant(knee, load, q, (FLEXION,), settle=True).balanced(least)
    rows = PRESCRIBED if len(knee.muscles.names) > len(PRESCRIBED) else (FLEXION,)
    polytope, capacity, passive = balance(variant, q, load, rows)
    # through the central coordination itself: it holds the motion to the balance's tolerance,
    # and a member exactly keeps a polytope that is thin there from rounding to empty
    polytope = Polytope(polytope.A, polytope.A @ variant.muscles.activation, polytope.lower, polytope.upper)
    return Instant(variant, load, q, rows), polytope, capacity, passive


def _balanced(instant: Instant, activation: np.ndarray) -> tuple[np.ndarray, KneeModel]:
    """A coordination's equilibrium; where Newton alone stalls (an extreme coordination
    whose knee is near-singular), settled by the damped dynamics first, as the central
    coordination is (slow, so only then)."""
    try:
        return instant.balanced(activation)
    except ConvergenceError:
        return Instant(instant.knee, instant.load, instant.q, instant.rows, settle=True).balanced(activation)


def simulate_gait(knee: KneeModel, loads: KneeLoads, muscle_bounds: bool = True, samples: int = 0,
                  rng: np.random.Generator | None = None) -> GaitResult:
    """The strain intervals of every bundle of ``knee`` (and the muscles' force bounds, by
    HiGHS, if ``muscle_bounds``) at each instant of ``loads``, already scaled to the knee's
    body (``KneeLoads.scaled``)."""
    started = time.perf_counter()
    knee = weightless(knee)
    rng = rng or np.random.default_rng(0)
    names, muscles = knee.bundles.names, knee.muscles.names
    tone = knee
    q_previous, points, warnings = None, [], []
    for k, flexion_deg in enumerate(loads.flexion_deg):
        flexion = float(np.radians(flexion_deg))
        load = engine_load(knee, loads.force_n[k], loads.moment_nm[k])
        q_start = _first_pose(tone, flexion, load) if q_previous is None else follow_flexion(knee, q_previous, flexion)
        percent = float(loads.percent_cycle[k])
        where = f"{percent:.0f} % of the gait cycle"

        def load_from(s, k=k):
            return engine_load(knee, (1 - s) * loads.force_n[k - 1] + s * loads.force_n[k],
                               (1 - s) * loads.moment_nm[k - 1] + s * loads.moment_nm[k])

        try:
            instant, polytope, capacity, passive = central(tone, load, q_start, load_from if k else None)
            vertices = polytope.vertices()
        except Infeasible:
            raise ConvergenceError(f"at {where} the model's muscles cannot hold the measured knee moment "
                                   f"({loads.moment_nm[k][0]:.0f} N m): the trial is beyond this knee") from None
        members = np.vstack([vertices, polytope.sample(samples, rng)]) if samples else vertices
        strains, forces, failed, residual, left_out = [], [], 0, 0.0, 0
        for a in members:
            try:
                q, variant = _balanced(instant, a)
            except ConvergenceError:
                failed += 1
                continue
            strain, tension, unheld = instant.read(variant, q)
            if unheld > HELD_NM:
                left_out += 1
                continue
            strains.append(strain)
            forces.append(tension)
            residual = max(residual, unheld)
        if not strains:
            raise ConvergenceError(f"at {where} no muscle coordination found an equilibrium")
        if failed:
            warnings.append(f"{where}: {failed} of {len(members)} muscle coordinations found no equilibrium; "
                            "the intervals there cover the others")
        strains, forces = np.array(strains), np.array(forces)
        bounds = {}
        if muscle_bounds:
            lo, hi = polytope.bounds()
            bounds = {name: MuscleBounds(min_n=float(passive[j] + capacity[j] * lo[j]),
                                         max_n=float(passive[j] + capacity[j] * hi[j])) for j, name in enumerate(muscles)}
        points.append(GaitPoint(
            time_s=float(loads.time_s[k]), percent_cycle=percent,
            phase="stance" if loads.stance[k] else "swing", flexion_deg=float(flexion_deg),
            knee_load=KneeLoad(force_n=loads.force_n[k].tolist(), moment_nm=loads.moment_nm[k].tolist()),
            muscles=bounds, coordinations=len(strains), left_out=left_out, unbalanced_moment_nm=residual,
            ligaments={name: LigamentInterval(strain_min=float(strains[:, e].min()), strain_max=float(strains[:, e].max()),
                                              force_min_n=float(forces[:, e].min()), force_max_n=float(forces[:, e].max()))
                       for e, name in enumerate(names)}))
        q_previous, tone = instant.q, instant.knee
    return GaitResult(elapsed_s=time.perf_counter() - started, body_mass_kg=loads.body_mass_kg,
                      stature_m=loads.stature_m, toe_off_pct=loads.toe_off_pct, points=points, warnings=warnings)
