"""Log-in throttling and sessions (api/throttle.py), in the test's process on SQLite and
PostgreSQL, each client from an address of its own (as a trusted proxy's X-Forwarded-For
would give it): failures count, not log-ins; a username is delayed, doubling to a cap,
never locked, and a stranger's guessing does not keep its user out; the current-password
check is on the same throttle; an unused log-in is refused after
ACLDSS_SESSION_IDLE_MINUTES; a 422 never echoes a password.  Which X-Forwarded-For is
believed, and the limits shared by several API processes, are
tests/service/test_forwarded_for.py's."""

import time
from datetime import timedelta

import httpx
import pytest
from acldss.db.models import Token, TokenKind, as_utc, now
from in_process import in_process
from sqlalchemy import select, update

CAP_S = 4  # ACLDSS_LOGIN_MAX_DELAY_S


@pytest.fixture(scope="module", params=["sqlite", "postgresql"])
def trusting(request, tmp_path_factory):
    """The API with the limits these tests reach; each test's clients have addresses of their own."""
    yield from in_process(tmp_path_factory.mktemp(request.param), request.param, ACLDSS_LOGIN_USER_FAILURES="3",
                          ACLDSS_LOGIN_ADDRESS_FAILURES="6", ACLDSS_LOGIN_MAX_DELAY_S=str(CAP_S))


@pytest.fixture(scope="module")
def trusting_admin(trusting):
    return trusting.user("admin", "admin")


def account(admin: httpx.Client, username: str) -> int:
    made = admin.post("/api/v1/users", json={"username": username, "password": "a-long-password", "role": "clinician"})
    assert made.status_code == 201, made.text
    return made.json()["id"]


def log_in(service, username: str, password: str = "wrong-password!", address: str = "127.0.0.1") -> httpx.Response:
    return service.client(address=address).post("/api/v1/auth/token", data={"username": username, "password": password})


def until(attempt, done, timeout_s: float = 60):
    """``attempt()`` repeated until ``done`` holds for its answer (a delay running out)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if done(answer := attempt()):
            return answer
        time.sleep(0.2)
    raise AssertionError(f"still {answer.status_code}: {answer.text}")


def retry_after(answer: httpx.Response) -> int:
    assert answer.status_code == 429, answer.text
    return int(answer.headers["retry-after"])


@pytest.mark.slow  # 14 log-ins, each hashed
def test_an_address_is_limited_by_its_failures_not_its_log_ins(trusting, trusting_admin):
    account(trusting_admin, "dr-busy")
    proxy_client = "10.1.0.1"
    assert [log_in(trusting, "dr-busy", "a-long-password", proxy_client).status_code for _ in range(8)] == [200] * 8
    assert [log_in(trusting, f"nobody-{i}", address=proxy_client).status_code for i in range(6)] == [401] * 6
    assert 0 < retry_after(log_in(trusting, "dr-busy", "a-long-password", proxy_client)) <= 900
    assert log_in(trusting, "dr-busy", "a-long-password", "10.1.0.2").status_code == 200  # its neighbour is not


@pytest.mark.slow  # it waits out delays of 2 and 4 s
def test_a_strangers_failures_delay_a_user_and_never_lock_them_out(trusting, trusting_admin):
    account(trusting_admin, "dr-target")
    stranger, own = "10.2.0.66", "10.2.0.1"

    def guess():
        return log_in(trusting, "dr-target", address=stranger)

    assert [guess().status_code for _ in range(3)] == [401] * 3  # ACLDSS_LOGIN_USER_FAILURES
    assert 1 <= retry_after(guess()) <= 2  # then 2 s after a failure,
    until(guess, lambda a: a.status_code != 429)
    assert 3 <= retry_after(guess()) <= 4  # 4 s after the next,
    assert until(guess, lambda a: a.status_code != 429).status_code == 401
    assert 3 <= retry_after(guess()) <= CAP_S  # and not 8 after the next: the cap
    # the stranger has just failed again and waits; the user, from an address of their own, does not
    assert log_in(trusting, "dr-target", "a-long-password", own).status_code == 200
    assert retry_after(guess()) <= CAP_S  # the user's success forgave nothing of the stranger's


def test_the_current_password_check_is_throttled_with_the_log_ins(trusting, trusting_admin):
    account(trusting_admin, "dr-pw")
    here = "10.3.0.1"
    token = log_in(trusting, "dr-pw", "a-long-password", here).json()["access_token"]
    me = trusting.client({"Authorization": f"Bearer {token}"}, address=here)

    def change(current: str):
        return me.post("/api/v1/users/me/password", json={"current_password": current,
                                                           "new_password": "another-long-password"})

    assert [change("not-my-password").status_code for _ in range(3)] == [403] * 3
    assert retry_after(change("a-long-password")) >= 1  # a stolen token is no way to guess the password
    assert retry_after(log_in(trusting, "dr-pw", "a-long-password", here)) >= 1  # the same counters
    assert until(lambda: change("a-long-password"), lambda a: a.status_code != 429).status_code == 204


def test_an_unused_log_in_is_refused_and_an_api_key_is_not(trusting, trusting_admin):
    uid = account(trusting_admin, "dr-idle")
    session = trusting.login("dr-idle")
    key = session.post("/api/v1/auth/api-keys", json={"name": "nightly"}).json()["access_token"]
    script = trusting.client({"Authorization": f"Bearer {key}"})
    engine = trusting.database()

    def unused_for(minutes: float) -> None:
        with engine.begin() as connection:
            connection.execute(update(Token).where(Token.user_id == uid)
                               .values(last_used_at=now() - timedelta(minutes=minutes)))

    unused_for(31)  # ACLDSS_SESSION_IDLE_MINUTES' default is 30
    refused = session.get("/api/v1/users/me")
    assert refused.status_code == 401 and "unused" in refused.text
    assert script.get("/api/v1/users/me").status_code == 200
    again = trusting.login("dr-idle")
    unused_for(29)
    assert again.get("/api/v1/users/me").status_code == 200
    with engine.connect() as connection:  # that use counts: the token is fresh again
        used = connection.scalar(select(Token.last_used_at).where(Token.user_id == uid, Token.kind == TokenKind.SESSION)
                                 .order_by(Token.id.desc()).limit(1))
    assert now() - as_utc(used) < timedelta(minutes=1)
    engine.dispose()


def test_a_422_never_echoes_a_password(trusting, trusting_admin):
    account(trusting_admin, "dr-echo")
    me = trusting.login("dr-echo")
    answers = [
        trusting_admin.post("/api/v1/users", json={"username": "dr-short", "password": "tiny-secret"}),
        me.post("/api/v1/users/me/password", json={"current_password": "a-long-password", "new_password": "tiny-secret"}),
        me.post("/api/v1/users/me/password", json={"current_password": "my-current-secret"}),  # new one missing
        trusting.client().post("/api/v1/auth/token", data={"username": "dr-echo", "password": "form-secret",
                                                           "grant_type": "not-password"}),
    ]
    for answer in answers:
        assert answer.status_code == 422, answer.text
        assert not any(secret in answer.text for secret in ("tiny-secret", "my-current-secret", "form-secret")), answer.text
        assert all("loc" in error and "msg" in error for error in answer.json()["detail"])  # still says what is wrong
