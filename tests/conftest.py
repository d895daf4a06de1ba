import os
from pathlib import Path

import pytest
from acldss.knee.model import acl_deficient, load_model, with_spec
from acldss.knee.schema import SPHERICAL_MODEL, Gravity
from paths import SHARED
from service import (
    PATIENT,
    Service,
    clinician_made_by,
    drop_postgres,
    environment,
    free_port,
    patient_of,
    reset_postgres,
    reset_redis,
)

# A test's layer is its folder: these folders' tests carry the marker of the same name, and
# the service's and the browser's are slow too (each module starts a server, 15-25 s)
LAYER_MARKERS = {"service": ("service", "slow"), "browser": ("browser", "slow"), "opensim": ("opensim",)}


def pytest_collection_modifyitems(items):
    for item in items:
        for marker in LAYER_MARKERS.get(Path(item.path).parent.name, ()):
            item.add_marker(marker)

def pytest_sessionfinish(session):
    drop_postgres()  # this run's (or this worker's) PostgreSQL test database


# Plans in the tests go without the walking trial unless a test gives it (the gait column
# costs a plan about a second a candidate: most tests plan for other reasons); test_gait,
# test_reports' read-back and the web app's plan give it.
os.environ.setdefault("ACLDSS_GAIT_TRIAL", "off")


@pytest.fixture(scope="session")
def knee():
    return load_model()


@pytest.fixture(scope="session")
def hanging_knee(knee):
    """The default knee with the shank's weight on it (supine, heel unsupported), for the
    tests of gravity's forces and energy."""
    gravity = Gravity(orientation="supine", vector_m_per_s2=[-9.81, 0.0, 0.0])
    return with_spec(knee, knee.spec.model_copy(update={"gravity": gravity}))


@pytest.fixture(scope="session")
def acl_deficient_knee(knee):
    return acl_deficient(knee)


@pytest.fixture(scope="session")
def spherical_knee():
    """The first round's knee (models/knee/spherical.toml: one sphere per condyle, no
    meniscal horn), kept beside the default for comparison."""
    return load_model(SPHERICAL_MODEL)


@pytest.fixture(scope="session")
def shared_testdata():
    path = SHARED / "testdata"
    if not path.is_dir():
        pytest.fail(f"shared test data not found at {path}")
    return path


@pytest.fixture(scope="module")
def start_service(tmp_path_factory):
    """Starts real servers, stopped when the module ends:
    ``start_service(name, backend="sqlite", workers=1, api_workers=2, **environment)``; ``workers=None``
    makes the service without starting it (a test that starts its own processes)."""
    started = []

    def start(name: str, backend: str = "sqlite", workers: int | None = 1, api_workers: int = 2, **extra) -> Service:
        if backend == "postgresql":
            reset_postgres()
            reset_redis()
        svc = Service(environment(tmp_path_factory.mktemp(name), backend, **extra), free_port())
        svc.backend = backend
        started.append(svc)
        if workers is not None:
            svc.serve(workers=workers, api_workers=api_workers)
        return svc

    yield start
    for svc in started:
        svc.stop()


# A module's started server is its own ``service`` fixture; these build on whichever it is.
@pytest.fixture(scope="module")
def admin(service):
    return service.user("admin", "admin")


@pytest.fixture(scope="module")
def clinician(service, admin):
    return clinician_made_by(admin, service, "dr-a")


@pytest.fixture(scope="module")
def patient(clinician):
    return patient_of(clinician, PATIENT)
