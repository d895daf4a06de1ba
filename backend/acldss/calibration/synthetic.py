"""A synthetic examination: the tests the engine simulates on a known knee, with noise at
each device's assumed level (``inputs.DEVICE_NOISE``), at the load levels the protocols
read by default.  What the fit's tests and benches recover knees from, and how a research
engineer checks what an examination can identify before asking a patient for it."""

from __future__ import annotations

import numpy as np

from ..knee.model import KneeModel, acl_deficient, with_bundle_parameters
from ..protocols.stress import TESTS, default_levels, simulate
from .inputs import DEVICE_NOISE, Examination

DEVICES = {"mm": "KT-1000", "deg": "instrumented"}


def synthetic_examination(true: KneeModel, kinds, knees=("injured", "contralateral"), seed: int = 0) -> Examination:
    """The tests ``kinds`` of each of ``knees`` simulated on ``true`` (its ACL removed for the
    injured knee), every loaded reading with its device's noise (readings kept >= 0)."""
    rng = np.random.default_rng(seed)
    tests = []
    for side in knees:
        model = acl_deficient(true) if side == "injured" else true
        for kind in kinds:
            test = TESTS[kind]
            levels = default_levels(test)
            device = DEVICES[test.unit]
            noise = DEVICE_NOISE[test.unit][device]
            readings = np.array(simulate(model, kind, levels=levels).readings())
            readings[1:] += rng.normal(0.0, noise, len(levels) - 1)
            tests.append({"kind": kind, "knee": side, "device": device,
                          "points": [{test.magnitude_field: a, test.reading: max(float(b), 0.0)}
                                     for a, b in zip(levels, readings, strict=True)]})
    reference = true.spec.reference_subject
    return Examination.model_validate({"patient": {"height_m": reference.height_m, "mass_kg": reference.mass_kg,
                                                   "side": true.spec.side}, "tests": tests})


def perturbed_knee(knee: KneeModel, seed: int = 1) -> KneeModel:
    """A knee a fit does not start from: every bundle's stiffness moved by a log-normal
    factor (sd 15 %) and its reference strain by a normal shift (sd 0.01)."""
    rng = np.random.default_rng(seed)
    n = knee.n_bundles
    return with_bundle_parameters(knee, knee.bundles.names, knee.bundles.stiffness * np.exp(rng.normal(0, 0.15, n)),
                                  knee.reference_strain + rng.normal(0, 0.01, n))
