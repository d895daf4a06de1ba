"""The generic knee's figures beside their published values (the same ranges the tests
assert; acldss/protocols/plausibility.py names each source).

    python bench/plausibility.py [--model PATH] [--json]

With ``--json``: every figure with ``model`` (a value, or [min, max] where every angle's must
lie in the range), ``low``, ``high`` (null: no upper bound), ``ok`` and ``source``.

Then the ACL in the measured walk (the configured trial, acldss.config.gait_trial), as
intervals over every muscle coordination, beside published estimates.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass

import numpy as np
from acldss.config import gait_trial
from acldss.gait.inverse_dynamics import Trial, knee_loads
from acldss.gait.simulate import simulate_gait
from acldss.knee.model import bundle_indices, load_model
from acldss.protocols.plausibility import ANGLES_DEG, PUBLISHED, figures, holds


def _shown(value) -> str:
    if isinstance(value, tuple):
        return f"{value[0]:.2f}-{value[1]:.2f}"
    return f"{value:.2f}"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    knee = load_model(args.model)
    result = figures(knee)
    if args.json:
        print(json.dumps({key: {"model": list(result[key]) if isinstance(result[key], tuple) else result[key],
                                "low": published.low, "high": None if published.high == np.inf else published.high,
                                "ok": holds(key, result[key]), "source": published.source}
                          for key, published in PUBLISHED.items()}, indent=1))
        return
    curves = result["curves"]
    print("anterior translation (mm) at 89 / 134 N, intact and ACL-deficient")
    print(f"{'flexion':>8s} {'intact':>14s} {'ACL-deficient':>16s}")
    for angle in ANGLES_DEG:
        i, d = curves["intact"][angle], curves["acl_deficient"][angle]
        print(f"{angle:8.0f} {i[89.0]:6.2f} / {i[134.0]:5.2f} {d[89.0]:8.2f} / {d[134.0]:5.2f}")
    print()
    print(f"{'figure':36s} {'model':>11s}  {'':4s} published")
    for key, published in PUBLISHED.items():
        mark = "ok" if holds(key, result[key]) else "MISS"
        print(f"{key:36s} {_shown(result[key]):>11s}  {mark:4s} {published}")
    _walk(knee)


def _walk(knee):
    """The intact ACL's force and strain over stance of the measured walk."""
    if (folder := gait_trial()) is None:
        print("\nno walking trial configured (ACLDSS_GAIT_TRIAL): the walk's ACL figures are left out")
        return
    body = knee.spec.reference_subject
    walk = simulate_gait(knee, knee_loads(Trial.in_directory(folder)).scaled(body.mass_kg, body.height_m))
    stance = [p for p in walk.points if p.phase == "stance"]
    acl = [(p, _bundle(knee, p, "aACL"), _bundle(knee, p, "pACL")) for p in stance]
    peak, a, b = max(acl, key=lambda t: t[1].force_max_n + t[2].force_max_n)
    strain = max(acl, key=lambda t: max(t[1].strain_max, t[2].strain_max))
    early = [t for t in acl if t[0].percent_cycle <= 20.0]
    ep, ea, eb = max(early, key=lambda t: t[1].force_max_n + t[2].force_max_n)
    print(f"\nthe measured walk ({walk.points[0].time_s:.2f}-{walk.points[-1].time_s:.2f} s of the trial), scaled to "
          f"{body.mass_kg:g} kg, {body.height_m:g} m; intervals over every muscle coordination that holds the motion")
    print(f"{'ACL force over stance, at most (N)':52s} {a.force_max_n + b.force_max_n:6.0f} at {peak.percent_cycle:.0f} % "
          f"of the cycle ({peak.flexion_deg:.0f} deg), at least {a.force_min_n + b.force_min_n:.0f} there")
    print(f"{'ACL force in early stance (<= 20 %), at most (N)':52s} {ea.force_max_n + eb.force_max_n:6.0f} at "
          f"{ep.percent_cycle:.0f} %")
    print(f"{'':52s} published: 303 N peak, early single stance (Shelburne, Pandy, Anderson & Torry 2004, "
          "J Biomech 37:797; a static-optimisation walk)")
    worst = max(strain[1].strain_max, strain[2].strain_max)
    print(f"{'ACL strain over stance, at most':52s} {worst * 100:6.1f} % at {strain[0].percent_cycle:.0f} % "
          f"({strain[0].flexion_deg:.0f} deg)")
    print(f"{'':52s} published: 13 +- 2 % in mid-stance near extension, in vivo (Taylor et al. 2013, "
          "J Biomech 46:478)")


@dataclass
class BundleInterval:
    force_min_n: float
    force_max_n: float
    strain_max: float


def _bundle(knee, point, name: str) -> BundleInterval:
    """A surgeon's bundle at a gait instant: its one element, or its strands together (a measured
    knee's aACL is ACLam1..6: forces summed, which bounds the bundle's interval from outside, and
    the most strained strand's strain)."""
    strands = [point.ligaments[knee.bundles.names[i]] for i in bundle_indices(knee, name)]
    return BundleInterval(sum(s.force_min_n for s in strands), sum(s.force_max_n for s in strands),
                          max(s.strain_max for s in strands))


if __name__ == "__main__":
    main()
