"""The validation page's table and plot, made from what `bench/plausibility.py --json` wrote
into docs/generated/plausibility.json. The bench takes minutes on a machine whose engine is
not compiled yet, so the build reads its committed output, and
tests/docs/test_generated_figures.py fails when that output and the bench's disagree."""

from __future__ import annotations

import io
import json
from functools import cache
from pathlib import Path

FIGURES = Path(__file__).resolve().parents[1] / "generated" / "plausibility.json"
COMMAND = "python3 bench/plausibility.py --json > docs/generated/plausibility.json"


@cache
def figures() -> dict:
    data = json.loads(FIGURES.read_text())
    for key, figure in data.items():
        missing = {"model", "low", "high", "ok", "source"} - set(figure)
        if missing:
            raise ValueError(f"{FIGURES}: {key} lacks {', '.join(sorted(missing))}; run {COMMAND}")
    return data


def unit(key: str) -> str:
    """The unit a figure's name ends with (the bench's naming), else none: a ratio."""
    return {"mm": "mm", "deg": "deg"}.get(key.rsplit("_", 1)[-1], "")


def _value(model) -> str:
    if isinstance(model, list):
        return f"{model[0]:.2f}-{model[1]:.2f}"
    return f"{model:.2f}"


def _range(figure: dict) -> str:
    if figure["high"] is None:
        return f">= {figure['low']:g}"
    return f"{figure['low']:g}-{figure['high']:g}"


def table() -> str:
    data = figures()
    held = sum(f["ok"] for f in data.values())
    lines = [f"{held} of {len(data)} figures lie within their published ranges.", "",
             "| figure | model | published | within | source |", "|---|---|---|---|---|"]
    for key, f in data.items():
        source = " ".join(f["source"].split()).replace("|", "\\|")
        measure = f" {unit(key)}" if unit(key) else ""
        lines.append(f"| `{key}` | {_value(f['model'])}{measure} | {_range(f)}{measure} | "
                     f"{'yes' if f['ok'] else '**no**'} | {source} |")
    return "\n".join(lines) + "\n"


def plot_svg() -> bytes:
    """One row a figure, on its own scale: the published range as a band (open-ended ones
    run to the right edge), the model's value as a dot, or as a bar where it is a span over
    angles that must all lie in the range."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = figures()
    plt.rcParams["svg.hashsalt"] = "acldss-manual"  # the same figures give the same file
    fig, axes = plt.subplots(len(data), 1, figsize=(7.5, 0.62 * len(data) + 0.6), squeeze=False)
    for ax, (key, f) in zip(axes[:, 0], data.items(), strict=True):
        values = f["model"] if isinstance(f["model"], list) else [f["model"], f["model"]]
        high = f["high"] if f["high"] is not None else max(values[1], f["low"]) * 1.3
        left = min(values[0], f["low"]) - 0.15 * (high - f["low"])
        right = max(values[1], high) + 0.15 * (high - f["low"])
        ax.axvspan(f["low"], high if f["high"] is not None else right, color="#9ecae1", alpha=0.7, lw=0)
        if f["high"] is None:
            ax.text(right, 0.55, "no upper bound", ha="right", va="bottom", fontsize=6.5, color="#3a6d8c")
        colour = "#08519c" if f["ok"] else "#cb181d"
        if values[0] == values[1]:
            ax.plot([values[0]], [0], "o", color=colour, ms=7)
        else:
            ax.plot(values, [0, 0], "-", color=colour, lw=5, solid_capstyle="butt")
        ax.set_xlim(left, right)
        ax.set_ylim(-1, 1)
        ax.set_yticks([])
        ax.tick_params(axis="x", labelsize=7, pad=1)
        ax.set_xlabel(unit(key) or "ratio", fontsize=7, labelpad=0)
        ax.set_title(key, fontsize=8, loc="left", pad=2, family="monospace")
        for side in ("left", "right", "top"):
            ax.spines[side].set_visible(False)
    fig.suptitle("The generic knee (dot or bar) against published ranges (band)", fontsize=9)
    fig.tight_layout(h_pad=0.4)
    out = io.StringIO()
    fig.savefig(out, format="svg", metadata={"Date": None})
    plt.close(fig)
    return out.getvalue().encode()
