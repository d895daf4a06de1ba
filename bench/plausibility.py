"""The generic knee's figures beside their published values (the same ranges the tests
assert; acldss/protocols/plausibility.py names each source).

    python bench/plausibility.py [--model PATH]
"""

from __future__ import annotations

import argparse

from acldss.knee.model import load_model
from acldss.protocols.plausibility import ANGLES_DEG, PUBLISHED, figures, holds


def _shown(value) -> str:
    if isinstance(value, tuple):
        return f"{value[0]:.2f}-{value[1]:.2f}"
    return f"{value:.2f}"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model")
    result = figures(load_model(parser.parse_args().model))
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


if __name__ == "__main__":
    main()
