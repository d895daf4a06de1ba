"""The image installs the wheel, not the checkout: its last stage copies only the built wheel
and the lock (no Docker engine runs on this machine; test_wheel.py runs the same steps natively)."""

from paths import ROOT


def stages() -> list[list[str]]:
    """The Dockerfile's instructions by stage, comments and blank lines left out."""
    found = []
    for line in (ROOT / "Dockerfile").read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if line.startswith("FROM "):
            found.append([])
        found[-1].append(line)
    return found


def test_the_image_installs_the_built_wheel_with_the_lock():
    *builders, image = stages()
    builder_name = next(line.split()[-1] for line in builders[-1] if line.startswith("FROM "))
    assert any("python -m build --wheel" in line for line in builders[-1])
    copies = [line.split() for line in image if line.startswith("COPY ")]
    assert ["--from=" + builder_name] in [c[1:2] for c in copies]  # the wheel, from the stage that built it
    assert all(c[1].startswith("--from=") or c[1] == "requirements.lock" for c in copies)  # no source
    (install,) = [line for line in image if "pip install" in line]
    assert "-c /tmp/requirements.lock" in install and ".whl" in install and " -e " not in install
