"""The generic knee's figures against the published ranges its tests assert
(reference-data.md section 5).

    python bench/plausibility.py [--model PATH]
"""

from __future__ import annotations

import argparse

import numpy as np

from acldss.knee.model import acl_deficient, load_model
from acldss.protocols.flexion import passive_flexion
from acldss.protocols.lachman import acl_load_share, lachman


def at(result, force):
    return next(p["anterior_translation_mm"] for p in result["points"] if p["force_n"] == force)


def bundle_mean(point, names):
    return float(np.mean([point["ligaments"][n]["strain"] for n in names]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model")
    knee = load_model(parser.parse_args().model)
    intact = lachman(knee, 25.0, [0, 67, 89, 134])
    deficient = lachman(acl_deficient(knee), 25.0, [0, 67, 89, 134])
    sweep = passive_flexion(knee, 80.0, 0.0, 1.0)["points"]
    acl = {p["flexion_deg"]: bundle_mean(p, ("aACL", "pACL")) for p in sweep}
    pcl = {p["flexion_deg"]: bundle_mean(p, ("aPCL", "pPCL")) for p in sweep}
    rotation = {p["flexion_deg"]: p["internal_rotation_deg"] for p in sweep}
    difference = at(deficient, 134) - at(intact, 134)
    rows = [
        ("intact translation at 67 N, 25 deg (mm)", at(intact, 67), "KT-2000 normals 3.51 (mean)"),
        ("intact translation at 89 N, 25 deg (mm)", at(intact, 89), "Daniel 1985: 3-13.5; KT-2000 mean 4.38"),
        ("ACL-deficient at 134 N (mm)", at(deficient, 134), ""),
        ("ACL-deficient minus intact at 134 N (mm)", difference, "> 3 rupture; IKDC C 6-10; patients 6.7"),
        ("ACL share of 110 N at 5 deg", acl_load_share(knee, 5.0, 110.0), "Woo 1999: most (>= 0.6)"),
        ("flexion of peak ACL strain (deg)", max(acl, key=acl.get), "near extension (<= 20)"),
        ("flexion of least ACL strain (deg)", min(acl, key=acl.get), "loosest at 40-50"),
        ("mean PCL strain at 0 / 40 / 80 deg", f"{pcl[0]:.3f} / {pcl[40]:.3f} / {pcl[80]:.3f}", "rises with flexion"),
        ("internal rotation at 30 / 0 deg (deg)", f"{rotation[30]:.2f} / {rotation[0]:.2f}",
         "screw home: external over the last 20-30 deg"),
    ]
    for label, value, published in rows:
        shown = f"{value:8.2f}" if isinstance(value, float) else f"{value:>8}"
        print(f"{label:44s} {shown}   {published}")


if __name__ == "__main__":
    main()
