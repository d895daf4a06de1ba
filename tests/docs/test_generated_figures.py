"""The manual's validation page reads docs/generated/plausibility.json (the bench takes minutes
on a machine whose engine is not compiled yet); these tests keep that file equal to what
bench/plausibility.py prints now, and the page's table true to the file."""

import json
import math
import subprocess
import sys

import pytest
from paths import ROOT

COMMITTED = ROOT / "docs" / "generated" / "plausibility.json"
REGENERATE = "python3 bench/plausibility.py --json > docs/generated/plausibility.json"


def _differences(committed: dict, measured: dict) -> list[str]:
    """Each figure whose value, range, verdict or source differs beyond round-off."""
    found = [f"{key}: {'only in the committed file' if key in committed else 'not in the committed file'}"
             for key in committed.keys() ^ measured.keys()]
    for key in committed.keys() & measured.keys():
        old, new = committed[key], measured[key]
        for field in ("low", "high", "ok", "source"):
            if old[field] != new[field]:
                found.append(f"{key}.{field}: committed {old[field]!r}, the bench {new[field]!r}")
        old_values = old["model"] if isinstance(old["model"], list) else [old["model"]]
        new_values = new["model"] if isinstance(new["model"], list) else [new["model"]]
        if len(old_values) != len(new_values) or not all(
                math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9) for a, b in zip(old_values, new_values, strict=False)):
            found.append(f"{key}.model: committed {old['model']}, the bench {new['model']}")
    return sorted(found)


@pytest.mark.slow
def test_the_committed_figures_are_what_the_bench_prints():
    run = subprocess.run([sys.executable, "bench/plausibility.py", "--json"], cwd=ROOT, capture_output=True,
                         text=True, timeout=1200)
    assert run.returncode == 0, run.stderr
    differences = _differences(json.loads(COMMITTED.read_text()), json.loads(run.stdout))
    assert not differences, f"the manual's figures are stale ({REGENERATE}):\n" + "\n".join(differences)


def test_a_changed_figure_is_found():
    committed = json.loads(COMMITTED.read_text())
    key = next(iter(committed))
    moved = json.loads(COMMITTED.read_text())
    value = moved[key]["model"]
    moved[key]["model"] = [v * 1.001 for v in value] if isinstance(value, list) else value * 1.001
    assert _differences(committed, moved) == [f"{key}.model: committed {value}, the bench {moved[key]['model']}"]
    rounded = json.loads(COMMITTED.read_text())
    rounded[key]["model"] = [v * (1 + 1e-9) for v in value] if isinstance(value, list) else value * (1 + 1e-9)
    assert _differences(committed, rounded) == []


def test_the_page_marks_a_figure_outside_its_range(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "docs" / "hooks"))
    import validation_figures

    figures = json.loads(COMMITTED.read_text())
    key = next(k for k, figure in figures.items() if figure["ok"])
    figures[key]["ok"] = False
    holding = sum(figure["ok"] for figure in figures.values())
    path = tmp_path / "plausibility.json"
    path.write_text(json.dumps(figures))
    monkeypatch.setattr(validation_figures, "FIGURES", path)
    validation_figures.figures.cache_clear()
    try:
        table = validation_figures.table()
    finally:
        validation_figures.figures.cache_clear()
    assert table.startswith(f"{holding} of {len(figures)} figures lie within their published ranges.")
    row = next(line for line in table.splitlines() if line.startswith(f"| `{key}` |"))
    assert "| **no** |" in row
    assert sum("| yes |" in line for line in table.splitlines()) == holding
