"""The poses of a quasi-static test: the unloaded pose at the test's flexion, then the
equilibrium at each load level, reached by load continuation (or started from a nearby
knee's poses, as a calibration's consecutive parameter sets are)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..knee import equilibrium
from ..knee.equilibrium import ConvergenceError
from ..knee.forces import ExternalLoad
from ..knee.model import KneeModel


def loaded_poses(model: KneeModel, flexion_deg: float, levels: list[float], load_at: Callable[[float], ExternalLoad],
                 guess: tuple[np.ndarray, list[np.ndarray]] | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
    """The unloaded pose and the pose under ``load_at(level)`` at each level.  ``guess``,
    the poses of a nearby knee, starts each solve near its answer; where a guessed start
    fails, the level is reached by load continuation as without one."""
    q0 = None
    if guess is not None:
        try:
            q0 = equilibrium.solve(model, guess[0])
        except ConvergenceError:
            q0 = None
    if q0 is None:
        q0 = equilibrium.unloaded_pose(model, np.radians(flexion_deg))
    poses, previous = [], 0.0
    for k, level in enumerate(levels):
        q = q0 if not level else None
        if q is None and guess is not None:
            try:
                q = equilibrium.solve(model, guess[1][k], load_at(level))
            except ConvergenceError:
                q = None
        if q is None:
            q = equilibrium.follow_load(model, poses[-1] if poses else q0, load_at, previous, level)
        poses.append(q)
        previous = level
    return q0, poses


def check_levels(levels, field: str) -> list[float]:
    """A test's load levels as floats: finite, non-negative and increasing, else a
    ValueError naming ``field``."""
    values = [float(v) for v in levels]
    if not values or any(not np.isfinite(v) or v < 0 for v in values):
        raise ValueError(f"{field}: give non-negative, finite load levels")
    if any(b <= a for a, b in zip(values, values[1:], strict=False)):
        raise ValueError(f"{field}: load levels must increase")
    return values
