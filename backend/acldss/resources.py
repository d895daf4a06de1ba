"""Where the package's own files are, so that a wheel installed anywhere finds what a checkout does.

The model files, the web app, the migrations and the examples ship inside the package as
package data, ``acldss/data`` (pyproject.toml): in a checkout its entries are links to the
project's ``models/``, ``frontend/``, ``migrations/`` and ``examples/``, in a wheel copies of them.  Nothing else in the
package reaches outside it; the shared test data beside a checkout is only the default of the
settings that name such data (``checkout_shared``).
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

PACKAGE = files("acldss")
if not isinstance(PACKAGE, Path):  # StaticFiles and alembic read folders, not a zip's members
    raise RuntimeError(f"acldss is installed zipped ({PACKAGE}): install it as files, as pip does")

KNEE_MODELS = PACKAGE / "data" / "models" / "knee"  # the generic knees, their meshes, the published measurements
FRONTEND = PACKAGE / "data" / "frontend"  # the clinician web app's static files
MIGRATIONS = PACKAGE / "data" / "migrations"  # alembic's script folder
EXAMPLES = PACKAGE / "data" / "examples"  # the example examinations acldss demo seeds


def checkout_shared(name: str) -> Path | None:
    """``../shared/testdata/<name>`` beside the source checkout the package runs from (an
    editable install: the package is ``<checkout>/backend/acldss``), the default of
    ACLDSS_GAIT_TRIAL and ACLDSS_SHAPE_MODEL; None for an installed wheel, which has no default."""
    checkout = PACKAGE.parent.parent
    if PACKAGE.parent.name != "backend" or not (checkout / "pyproject.toml").is_file():
        return None
    return checkout.parent / "shared" / "testdata" / name
