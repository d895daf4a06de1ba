"""Which X-Forwarded-For a started server believes (uvicorn's proxy headers, set by `acldss
serve`): the proxies named by ACLDSS_TRUSTED_PROXIES or `acldss serve --forwarded-allow-ips`,
by default none; and the log-in limits shared by the API processes (attempts are rows of the
database, each log-in here on a new connection).  The throttle's own rules are
tests/api/test_login_throttling.py's."""

import httpx
import pytest
from acldss.db.models import AuditEntry
from sqlalchemy import create_engine, select


def database(service):
    return create_engine(service.env.get("ACLDSS_DATABASE_URL") or
                         f"sqlite:///{service.env['ACLDSS_DATA_DIR']}/acldss.db")


@pytest.fixture(scope="module")
def trusting(start_service):
    """A service behind a proxy on 127.0.0.1 (ACLDSS_TRUSTED_PROXIES), two API processes: its
    X-Forwarded-For names the client."""
    return start_service("trusting", workers=0, ACLDSS_TRUSTED_PROXIES="127.0.0.1", ACLDSS_LOGIN_USER_FAILURES="3",
                         ACLDSS_LOGIN_ADDRESS_FAILURES="6")


@pytest.fixture(scope="module")
def trusting_admin(trusting):
    return trusting.user("admin", "admin")


def account(admin: httpx.Client, username: str) -> int:
    made = admin.post("/api/v1/users", json={"username": username, "password": "a-long-password", "role": "clinician"})
    assert made.status_code == 201, made.text
    return made.json()["id"]


def log_in(service, username: str, password: str = "wrong-password!", address: str | None = None) -> httpx.Response:
    headers = {"X-Forwarded-For": address} if address else {}
    return httpx.post(f"{service.url}/api/v1/auth/token", data={"username": username, "password": password},
                      headers=headers, timeout=60)


def retry_after(answer: httpx.Response) -> int:
    assert answer.status_code == 429, answer.text
    return int(answer.headers["retry-after"])


def test_an_address_is_limited_by_its_failures_not_its_log_ins(trusting, trusting_admin):
    account(trusting_admin, "dr-busy")
    proxy_client = "10.1.0.1"
    assert [log_in(trusting, "dr-busy", "a-long-password", proxy_client).status_code for _ in range(8)] == [200] * 8
    assert [log_in(trusting, f"nobody-{i}", address=proxy_client).status_code for i in range(6)] == [401] * 6
    assert 0 < retry_after(log_in(trusting, "dr-busy", "a-long-password", proxy_client)) <= 900
    assert log_in(trusting, "dr-busy", "a-long-password", "10.1.0.2").status_code == 200  # its neighbour is not


@pytest.fixture(scope="module")
def untrusting(start_service):
    return start_service("untrusting", workers=0, ACLDSS_LOGIN_ADDRESS_FAILURES="3")


def test_a_forwarded_for_header_is_not_believed_by_default(untrusting):
    """uvicorn believes X-Forwarded-For from 127.0.0.1 unless told otherwise: any local client
    (or one the proxy passes through) would be a new address at each guess."""
    assert [log_in(untrusting, f"guess-{i}", address=f"203.0.113.{i}").status_code for i in range(3)] == [401] * 3
    assert retry_after(log_in(untrusting, "guess-9", address="203.0.113.99")) > 0
    engine = database(untrusting)
    with engine.connect() as connection:
        addresses = connection.scalars(select(AuditEntry.address).where(AuditEntry.outcome == "failed")).all()
    engine.dispose()
    assert addresses == ["127.0.0.1"] * 3


@pytest.fixture(scope="module")
def flagged(start_service):
    """`acldss serve --forwarded-allow-ips 127.0.0.1`: the proxy named on the command line."""
    svc = start_service("flagged", workers=None, ACLDSS_LOGIN_ADDRESS_FAILURES="2")
    svc.serve(workers=0, api_workers=1, options=("--forwarded-allow-ips", "127.0.0.1"))
    return svc


def test_serve_names_the_proxies_whose_forwarded_for_it_believes(flagged):
    assert [log_in(flagged, f"guess-{i}", address="198.51.100.1").status_code for i in range(2)] == [401] * 2
    assert retry_after(log_in(flagged, "guess-2", address="198.51.100.1")) > 0
    assert log_in(flagged, "guess-3", address="198.51.100.2").status_code == 401  # another client of the proxy
