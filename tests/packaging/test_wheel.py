"""The wheel a hospital installs: built from the checkout, installed with the lock's pins in a
clean virtual environment outside it, and run from a folder outside it, it migrates, plans
and serves from its own files (the model files, the web app and the migrations ship inside
the package: acldss/resources.py)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from acldss.calibration.synthetic import perturbed_knee, synthetic_examination
from acldss.db.migrate import alembic_config
from alembic.script import ScriptDirectory
from paths import ROOT
from service import Service, free_port
from sqlalchemy import create_engine, text

pytestmark = pytest.mark.slow

DATA_FOLDERS = ("models", "frontend", "migrations", "examples")
INSTALL_TIMEOUT_S = 1800  # every dependency, from pip's cache or the package index


def _project_files() -> list[str]:
    """The checkout's files as a fresh clone with the working tree's changes has them: tracked
    and untracked, less what .gitignore leaves out (caches, build output, data folders)."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard", "--deduplicate"],
                            cwd=ROOT, capture_output=True, check=True).stdout.decode().split("\0")
    return [name for name in listed if name and os.path.lexists(ROOT / name)]


def _shipped(name: str) -> bool:
    """Whether pyproject.toml's package data takes this file of a data folder."""
    folder, _, rest = name.partition("/")
    if folder == "migrations":
        return rest.endswith(".mako") or (rest.endswith(".py") and rest.count("/") <= 1)
    return folder in DATA_FOLDERS


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> tuple[Path, list[str]]:
    """A copy of the checkout to build from (links kept as links), so that no stale build/ of
    the checkout's own leaks into the wheel; and the copy's files."""
    copy = tmp_path_factory.mktemp("source")
    names = _project_files()
    for name in names:
        target = copy / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target, follow_symlinks=False)
    return copy, names


@pytest.fixture(scope="module")
def wheel(source, tmp_path_factory) -> Path:
    dist = tmp_path_factory.mktemp("dist")
    built = subprocess.run([sys.executable, "-m", "build", "--wheel", "--outdir", str(dist), str(source[0])],
                           capture_output=True, text=True, timeout=INSTALL_TIMEOUT_S)
    assert built.returncode == 0, built.stdout[-4000:] + built.stderr[-4000:]
    (path,) = dist.glob("acldss-*.whl")
    return path


@pytest.fixture(scope="module")
def outside(tmp_path_factory) -> Path:
    """The folder the installed commands run in, away from the checkout."""
    folder = tmp_path_factory.mktemp("elsewhere")
    assert not folder.resolve().is_relative_to(ROOT)
    return folder


@pytest.fixture(scope="module")
def venv(wheel, outside) -> Path:
    """A clean virtual environment (no system site-packages) with the wheel installed: its bin/."""
    folder = outside / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(folder)], check=True, timeout=300)
    installed = subprocess.run([str(folder / "bin" / "python"), "-m", "pip", "install", "-q", "-c",
                                str(ROOT / "requirements.lock"), str(wheel)],
                               capture_output=True, text=True, timeout=INSTALL_TIMEOUT_S, cwd=outside)
    assert installed.returncode == 0, installed.stdout[-4000:] + installed.stderr[-4000:]
    return folder / "bin"


def installed_env(outside: Path, data_dir: Path) -> dict:
    """The environment a new machine has: none of acldss's settings (so the defaults are the
    installed package's own: no walking trial, no shape model), a data folder of its own, and
    caches of its own (numba's compiled engine, the surface fields) kept for the module's tests."""
    env = {key: value for key, value in os.environ.items()
           if not key.startswith(("ACLDSS_", "NUMBA_")) and key not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    return {**env, "ACLDSS_DATA_DIR": str(data_dir), "NUMBA_CACHE_DIR": str(outside / "cache" / "numba"),
            "ACLDSS_CACHE_DIR": str(outside / "cache" / "fields")}


def run(venv: Path, outside: Path, env: dict, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([str(venv / "acldss"), *args], cwd=outside, env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_the_wheel_ships_every_data_file(wheel, source):
    with zipfile.ZipFile(wheel) as archive:
        data = {name.removeprefix("acldss/data/") for name in archive.namelist() if name.startswith("acldss/data/")}
    expected = {name for name in source[1] if _shipped(name)}
    assert {"models/knee/anatomic.toml", "frontend/index.html", "migrations/env.py", "examples/exam-both-knees.json"} <= expected
    assert data == expected


def test_the_installed_package_lives_outside_the_checkout(venv, outside):
    probe = ("import json, acldss, acldss.resources as r, acldss.config as c, acldss.knee.schema as s; "
             "print(json.dumps([acldss.__file__, str(s.DEFAULT_MODEL), str(r.FRONTEND), str(r.MIGRATIONS), "
             "str(c.gait_trial()), str(r.checkout_shared('gait'))]))")
    out = subprocess.run([str(venv / "python"), "-c", probe], cwd=outside, env=installed_env(outside, outside / "var"),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    package, model, frontend, migrations, trial, shared = json.loads(out.stdout)
    site = venv.parent.resolve()
    for path in (package, model, frontend, migrations):
        assert Path(path).resolve().is_relative_to(site) and not Path(path).resolve().is_relative_to(ROOT), path
    assert Path(model).is_file() and (Path(frontend) / "index.html").is_file()
    assert (trial, shared) == ("None", "None")  # no default trial beside an installed package


def test_the_installed_commands_migrate_and_say_what_they_lack(venv, outside, tmp_path):
    env = installed_env(outside, tmp_path / "data")
    out = run(venv, outside, env, "migrate")
    assert out.returncode == 0, out.stderr
    head = ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()
    engine = create_engine(f"sqlite:///{tmp_path / 'data' / 'acldss.db'}")
    with engine.connect() as connection:
        assert connection.scalar(text("SELECT version_num FROM alembic_version")) == head
        assert connection.scalar(text("SELECT count(*) FROM users")) == 0
    engine.dispose()
    out = run(venv, outside, env, "model", "landmarks")
    assert out.returncode != 0 and "shape-model" in out.stderr and "ACLDSS_SHAPE_MODEL" in out.stderr


def test_the_installed_cli_plans_an_examination(venv, outside, knee, tmp_path):
    exam = tmp_path / "exam.json"
    exam.write_text(synthetic_examination(perturbed_knee(knee), ("lachman",), seed=2).model_dump_json())
    options = tmp_path / "options.json"
    options.write_text(json.dumps({"bundles": ["single"], "tibial_offsets_mm": [[0, 0], [-5, 0]],
                                   "tensions": [{"pretension_n": 40}]}))
    env = installed_env(outside, tmp_path / "data")
    calibrated = run(venv, outside, env, "calibrate", "--exam", str(exam), "--starts", "2",
                     "--out", str(tmp_path / "knee.toml"))
    assert calibrated.returncode == 0, calibrated.stderr
    assert (tmp_path / "knee-intact-twin.toml").is_file()
    planned = run(venv, outside, env, "plan", "--model", str(tmp_path / "knee.toml"), "--candidates", str(options),
                  "--no-cache", "--json")
    assert planned.returncode == 0, planned.stderr
    result = json.loads(planned.stdout)
    assert sorted(c["rank"] for c in result["candidates"]) == [1, 2] and not result["failed"]
    assert "no walking trial" in result["gait_note"]  # the installed package's default: none, and the plan says so


@dataclass
class InstalledService(Service):
    """The service started with the installed ``acldss`` command, in a folder outside the checkout."""

    bin: Path | None = None
    cwd: Path | None = None

    def cli(self, *args, stdin: str = "") -> subprocess.CompletedProcess:
        return subprocess.run([str(self.bin / "acldss"), *args], input=stdin, env=self.env, cwd=self.cwd,
                              capture_output=True, text=True, timeout=300)

    def start(self, *args) -> subprocess.Popen:
        process = subprocess.Popen([str(self.bin / "acldss"), *args], env=self.env, cwd=self.cwd,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        self.processes.append(process)
        return process


def test_the_installed_service_serves_the_web_app_and_the_generic_knee(venv, outside, source, tmp_path):
    built_from = source[0]
    service = InstalledService(env=installed_env(outside, tmp_path / "data"), port=free_port(), bin=venv, cwd=outside)
    try:
        service.serve(workers=0, api_workers=1)
        page = httpx.get(f"{service.url}/", timeout=30)
        assert page.status_code == 200 and page.text == (built_from / "frontend" / "index.html").read_text()
        script = httpx.get(f"{service.url}/js/main.js", timeout=30)
        assert script.status_code == 200 and script.text == (built_from / "frontend" / "js" / "main.js").read_text()
        admin = service.user("first-admin", "admin")
        (generic,) = admin.get("/api/v1/models").json()["items"]
        model = admin.get(f"/api/v1/models/{generic['content_hash']}")
        assert model.status_code == 200 and model.text == (built_from / "models" / "knee" / "anatomic.toml").read_text()
    finally:
        service.stop()
