"""Imports run one way (ARCHITECTURE.md, "Layers"): every module of the package imports
only from its own layer and the layers below it, at the top of a file or inside a function."""

import ast

from paths import PACKAGE

ENGINE = {"knee"}
BELOW = {
    "knee": set(), "config": set(), "parallel": set(), "process_tree": set(),
    "protocols": ENGINE,
    "gait": ENGINE,
    "opensim": ENGINE | {"protocols"},
    "calibration": ENGINE | {"protocols", "parallel"},
    "planning": ENGINE | {"protocols", "parallel", "gait"},
    "outcomes": ENGINE | {"calibration", "parallel"},
    "viewer": ENGINE | {"protocols", "planning", "gait"},
    "reports": ENGINE | {"protocols", "parallel", "calibration", "planning", "outcomes", "gait"},
    "db": {"config"},
    "jobs": ENGINE | {"protocols", "parallel", "calibration", "planning", "reports", "outcomes", "gait", "db",
                      "config"},
    "api": ENGINE | {"protocols", "parallel", "calibration", "planning", "reports", "viewer", "opensim", "outcomes",
                     "gait", "jobs", "db", "config"},
}
BELOW["demo"] = BELOW["api"] | {"api"}  # beside the command line: it seeds the service through the API
BELOW = {layer: below | {"resources"} for layer, below in BELOW.items()}  # where the package's own files are
BELOW["resources"] = set()


def imported_layers(source: str, parts: tuple[str, ...]) -> set[str]:
    """The package's top-level modules that ``source``, a module in the package's folder
    ``parts``, imports (relative or absolute)."""
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = list(parts[: len(parts) - node.level + 1])
            target = base + (node.module.split(".") if node.module else [alias.name for alias in node.names][:1])
            out.add(target[0])
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("acldss."):
            out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("acldss.")}
    return out


def test_no_module_imports_from_a_layer_above_it():
    wrong = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        layer = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        if layer in ("cli", "__init__"):
            continue  # the command line sits on top of everything
        for target in imported_layers(path.read_text(), rel.parts[:-1]) - {layer} - BELOW[layer]:
            wrong.append(f"{rel} imports {target}")
    assert not wrong, wrong


def test_the_checker_reads_relative_absolute_and_nested_imports():
    source = "from .forces import x\nfrom ..api import schemas\nimport acldss.db.models\n" \
             "def f():\n    from acldss.jobs.queue import enqueue\n"
    assert imported_layers(source, ("knee",)) == {"knee", "api", "db", "jobs"}
