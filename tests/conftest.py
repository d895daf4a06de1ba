from pathlib import Path

import pytest

from acldss.knee.model import acl_deficient, load_model

SHARED = Path(__file__).resolve().parents[2] / "shared"


@pytest.fixture(scope="session")
def knee():
    return load_model()


@pytest.fixture(scope="session")
def acl_deficient_knee(knee):
    return acl_deficient(knee)


@pytest.fixture(scope="session")
def shared_testdata():
    path = SHARED / "testdata"
    if not path.is_dir():
        pytest.fail(f"shared test data not found at {path}")
    return path
