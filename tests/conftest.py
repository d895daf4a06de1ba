import os
from pathlib import Path

import pytest
from acldss.knee.model import acl_deficient, load_model, with_spec
from acldss.knee.schema import SPHERICAL_MODEL, Gravity
from service import PATIENT, clinician_made_by, patient_of

SHARED = Path(__file__).resolve().parents[2] / "shared"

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
