"""The search that chose the anatomic knee's free parameters (models/knee/anatomic.toml
says which): a penalty over the published behaviours of acldss.protocols.plausibility, and
Nelder-Mead from the model file's values.  It prints the penalty and figures of the model
file, then (with --search N) the best parameters found in N evaluations; it writes
nothing: copy the values into the model file by hand, with their reason.

    python bench/tune_anatomic.py [--search 100]
"""

from __future__ import annotations

import argparse

import numpy as np
from acldss.knee.model import compile_model
from acldss.knee.schema import DEFAULT_MODEL, KneeSpec, load_spec, tangent_facet_center
from acldss.protocols.plausibility import PUBLISHED, figures, holds
from scipy.optimize import minimize

BUNDLES = ("aACL", "pACL", "aPCL", "pPCL", "aMCL", "pMCL", "pDMCL")
# (name, low, high): reference strains, resting tone, medial dish radius (mm), meniscal horn
# width and rim height (mm), and the angle behind straight down (deg) at which the extension
# facet's arc meets the flexion sphere (the facet keeps the model file's radius)
PARAMETERS = [*((b, -0.25, 0.06) for b in BUNDLES), ("activation", 0.003, 0.02), ("dish_mm", 60.0, 150.0),
              ("meniscus_width_mm", 6.0, 12.0), ("meniscus_rim_mm", 4.0, 8.0), ("facet_junction_deg", 25.0, 55.0)]


def current(spec: KneeSpec) -> np.ndarray:
    ligaments = {b.name: b for b in spec.ligaments}
    medial = spec.contact.compartments[0]
    offset = np.subtract(medial.extension_facet.center_mm, medial.condyle_center_mm)
    junction = np.degrees(np.arctan2(offset[0], offset[1]))
    return np.array([*(ligaments[b].reference_strain for b in BUNDLES), spec.muscles[0].activation,
                     medial.plateau_dish_radius_mm, medial.meniscus.width_mm, medial.meniscus.rim_height_mm, junction])


def spec_with(spec: KneeSpec, x: np.ndarray) -> KneeSpec:
    p = dict(zip([name for name, _, _ in PARAMETERS], x, strict=True))
    d = spec.model_dump()
    for b in d["ligaments"]:
        if b["name"] in BUNDLES:
            b["reference_strain"] = float(p[b["name"]])
    for m in d["muscles"]:
        m["activation"] = float(p["activation"])
    medial = d["contact"]["compartments"][0]
    medial["plateau_dish_radius_mm"] = float(p["dish_mm"])
    medial["meniscus"].update(width_mm=float(p["meniscus_width_mm"]), rim_height_mm=float(p["meniscus_rim_mm"]))
    facet = medial["extension_facet"]
    facet["center_mm"] = tangent_facet_center(medial["condyle_center_mm"], medial["condyle_radius_mm"],
                                              facet["radius_mm"], float(p["facet_junction_deg"]))
    return KneeSpec.model_validate(d)


def penalty(spec: KneeSpec) -> tuple[float, dict]:
    """Squared misses of every published range (in each figure's own scale), 1e3 if a
    protocol fails."""
    try:
        result = figures(compile_model(spec))
    except Exception as err:  # noqa: BLE001 - a failed knee scores the worst
        return 1e3, {"error": str(err)}
    total = 0.0
    for key, published in PUBLISHED.items():
        values = result[key] if isinstance(result[key], tuple) else (result[key],)
        scale = max(abs(published.low), 1.0)
        for v in values:
            total += (max(published.low - v, 0.0, v - published.high) / scale) ** 2
    return total, result


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--search", type=int, default=0, help="evaluations of Nelder-Mead (default: none)")
    args = parser.parse_args()
    spec = load_spec(DEFAULT_MODEL)
    x0 = current(spec)
    low, high = np.array([p[1] for p in PARAMETERS]), np.array([p[2] for p in PARAMETERS])
    value, result = penalty(spec)
    print(f"model file: penalty {value:.4f}; " + ", ".join(f"{k} {'ok' if holds(k, result[k]) else 'MISS'}"
                                                          for k in PUBLISHED))
    if not args.search:
        return
    best = {"value": value, "x": x0}

    def objective(u):
        x = low + np.clip(u, 0.0, 1.0) * (high - low)
        v, _ = penalty(spec_with(spec, x))
        if v < best["value"]:
            best.update(value=v, x=x)
        return v

    minimize(objective, (x0 - low) / (high - low), method="Nelder-Mead", options={"maxfev": args.search})
    print(f"best penalty {best['value']:.4f}")
    for (name, _, _), v in zip(PARAMETERS, best["x"], strict=True):
        print(f"  {name:22s} {v:.4f}")


if __name__ == "__main__":
    main()
