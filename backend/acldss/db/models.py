"""The tables.  Patient data lives in patients, exam_tests, mri and the results of
their jobs; everything that reads or writes it leaves an audit row."""

from __future__ import annotations

import os
from datetime import UTC, date, datetime
from enum import StrEnum

from sqlalchemy import (
    JSON,
    Date,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
    false,
    inspect,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class JobStatus(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"


class JobKind(StrEnum):
    CALIBRATION = "calibration"
    PLAN = "plan"
    LACHMAN = "lachman"
    REPORT = "report"
    OPTIMISE = "optimise"  # the best tunnel position on a finished plan's knees


class Role(StrEnum):
    CLINICIAN = "clinician"
    ADMIN = "admin"


class TokenKind(StrEnum):
    SESSION = "session"  # a log-in; expires
    API_KEY = "api_key"  # for scripts; until revoked or expired (ACLDSS_API_KEY_DAYS)
    VIEWER = "viewer"  # one plan's 3D viewer for 30 minutes; never an API credential


class Outcome(StrEnum):
    """An audit row's ``outcome``: done, or why it was refused."""

    OK = "ok"
    FAILED = "failed"  # a wrong password
    THROTTLED = "throttled"  # refused by the log-in throttle before any password was checked
    DENIED = "denied"  # another's object, an admin's route, a viewer link that no longer holds


def now() -> datetime:
    return datetime.now(UTC)


def as_utc(moment: datetime | None) -> datetime | None:
    """SQLite hands back naive datetimes; they were written in UTC."""
    if moment is None or moment.tzinfo is not None:
        return moment
    return moment.replace(tzinfo=UTC)


class Base(DeclarativeBase):
    type_annotation_map = {datetime: DateTime(timezone=True), dict: JSON, list: JSON}


class User(Base):
    __tablename__ = "users"
    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16))  # clinician | admin
    disabled: Mapped[bool] = mapped_column(default=False, server_default=false())  # every token refused
    # set by an admin: no log-in until the password is changed (api/routers/auth.py)
    must_change_password: Mapped[bool] = mapped_column(default=False, server_default=false())
    created_at: Mapped[datetime] = mapped_column(default=now)


class Token(Base):
    """A bearer credential: a login session or an API key, both expiring; revoking one
    deletes its row.  Only a hash of the token is stored."""

    __tablename__ = "tokens"
    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    kind: Mapped[str] = mapped_column(String(16))  # session | api_key | viewer
    name: Mapped[str | None] = mapped_column(String(64))
    expires_at: Mapped[datetime | None]
    created_at: Mapped[datetime] = mapped_column(default=now)
    last_used_at: Mapped[datetime | None]  # to api.deps.touch_every_s(): a write a minute, not one a request
    # a viewer link's: the log-in or API key that made it; cleared when that ends (log-out, a
    # new password), and the link with it
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("tokens.id", ondelete="SET NULL"), index=True)


class Patient(Base):
    __tablename__ = "patients"
    __table_args__ = (UniqueConstraint("owner_id", "code"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    owner_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    code: Mapped[str] = mapped_column(String(64), index=True)  # pseudonymous
    birth_year: Mapped[int]
    sex: Mapped[str] = mapped_column(String(8))
    height_m: Mapped[float] = mapped_column(Float)
    mass_kg: Mapped[float] = mapped_column(Float)
    injured_side: Mapped[str] = mapped_column(String(8))
    created_at: Mapped[datetime] = mapped_column(default=now)
    updated_at: Mapped[datetime] = mapped_column(default=now, onupdate=now)


class ExamTestRow(Base):
    """One stress test of the examination (``calibration.inputs.ExamTest``): its kind
    (``protocols.stress.TESTS``) and its points in that kind's fields."""

    __tablename__ = "exam_tests"
    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(32))
    device: Mapped[str] = mapped_column(String(16))
    flexion_deg: Mapped[float] = mapped_column(Float)
    knee: Mapped[str] = mapped_column(String(16))
    date: Mapped[date | None] = mapped_column(Date)
    points: Mapped[list]
    created_at: Mapped[datetime] = mapped_column(default=now)


class MriRow(Base):
    __tablename__ = "mri"
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), primary_key=True)
    acl_length_mm: Mapped[float | None] = mapped_column(Float)
    pcl_length_mm: Mapped[float | None] = mapped_column(Float)
    mcl_length_mm: Mapped[float | None] = mapped_column(Float)
    lcl_length_mm: Mapped[float | None] = mapped_column(Float)
    updated_at: Mapped[datetime] = mapped_column(default=now, onupdate=now)


class KneeModelRow(Base):
    """A model file, content-hashed: the generic knee, or a patient's calibrated knee and
    its intact twin."""

    __tablename__ = "knee_models"
    id: Mapped[int] = mapped_column(primary_key=True)
    content_hash: Mapped[str] = mapped_column(String(32), index=True)
    patient_id: Mapped[int | None] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), index=True)
    job_id: Mapped[str | None] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(16))  # calibrated | intact_twin
    spec_toml: Mapped[str] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=now)


class Job(Base):
    """The truth about a piece of work; the queue only carries its id."""

    __tablename__ = "jobs"
    # SQLite keeps a row's columns in order, and those after ``inputs`` (a model file, ~15 kB)
    # sit on its overflow pages: the quota's and the dispatcher's counts read these indexes only
    __table_args__ = (UniqueConstraint("owner_id", "idempotency_key"),
                      Index("ix_jobs_owner_status", "owner_id", "status"),
                      Index("ix_jobs_outbox", "status", "dispatch_pending", "owner_id", "not_before", "created_at"))
    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))  # calibration | plan | lachman
    owner_id: Mapped[int] = mapped_column(ForeignKey("users.id"), index=True)
    patient_id: Mapped[int | None] = mapped_column(ForeignKey("patients.id", ondelete="CASCADE"), index=True)
    status: Mapped[str] = mapped_column(String(16), index=True, default="queued")
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    message: Mapped[str] = mapped_column(String(200), default="")
    inputs: Mapped[dict]
    idempotency_key: Mapped[str | None] = mapped_column(String(128))
    batch_id: Mapped[str | None] = mapped_column(String(32), index=True)  # a report batch's jobs
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    error: Mapped[str | None] = mapped_column(Text)
    cancel_requested: Mapped[bool] = mapped_column(default=False)
    worker_id: Mapped[str | None] = mapped_column(String(64))
    lease_expires_at: Mapped[datetime | None]
    not_before: Mapped[datetime | None]  # retry backoff
    # the outbox (jobs/dispatch.py): set with every change to queued, cleared once on the queue
    dispatch_pending: Mapped[bool] = mapped_column(default=True, server_default=false(), index=True)
    dispatched_at: Mapped[datetime | None]
    created_at: Mapped[datetime] = mapped_column(default=now, index=True)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]


class Result(Base):
    __tablename__ = "results"
    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), unique=True)
    data: Mapped[dict]
    created_at: Mapped[datetime] = mapped_column(default=now)


class Artefact(Base):
    """A file a job made (a report's PDF and HTML), kept apart from its result so that
    reading a job's status or a batch's rows never loads them."""

    __tablename__ = "artefacts"
    __table_args__ = (UniqueConstraint("job_id", "name"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(64))  # pdf | html
    media_type: Mapped[str] = mapped_column(String(64))
    content: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(default=now)


class AddedCandidate(Base):
    """A what-if candidate a clinician added to a plan's ranking: kept with the plan (and
    removed with it), so that the ranking a surgeon built survives a reload and another
    device.  ``data`` is the ``WhatIfCandidate`` as computed on the plan's knees."""

    __tablename__ = "added_candidates"
    __table_args__ = (UniqueConstraint("job_id", "candidate_id"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    candidate_id: Mapped[str] = mapped_column(String(128))
    data: Mapped[dict] = mapped_column(JSON)
    added_by: Mapped[int] = mapped_column(ForeignKey("users.id"))
    created_at: Mapped[datetime] = mapped_column(default=now)


class LoginAttempt(Base):
    """A log-in attempt (or a password change's check of the current password), kept for
    the throttle's window: in the database, so that every API process counts the same
    attempts.  ``failed`` until the password is verified; ``at`` is when it failed."""

    __tablename__ = "login_attempts"
    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), index=True)
    address: Mapped[str] = mapped_column(String(64), index=True)
    failed: Mapped[bool] = mapped_column(default=True)
    at: Mapped[datetime] = mapped_column(default=now, index=True)


class AuditEntry(Base):
    """Who did what to which object.  A refusal (a failed or throttled log-in or password
    check, another's object, a viewer link that no longer holds) says so in ``outcome`` and
    carries the client's address and the username as typed: written in a transaction of its
    own, it outlives the request that was refused."""

    __tablename__ = "audit_log"
    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=now, index=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("users.id", ondelete="SET NULL"), index=True)
    action: Mapped[str] = mapped_column(String(16))  # read | create | update | delete
    resource: Mapped[str] = mapped_column(String(32))
    resource_id: Mapped[str | None] = mapped_column(String(64))
    patient_id: Mapped[int | None] = mapped_column(Integer, index=True)  # kept after the patient is deleted
    outcome: Mapped[str] = mapped_column(String(16), default="ok", server_default="ok")  # Outcome
    username: Mapped[str | None] = mapped_column(String(64))  # as typed at a log-in (64 characters at most)
    address: Mapped[str | None] = mapped_column(String(64))  # the client's, on refusals


ALLOW_DATA_LOSS = "ACLDSS_ALLOW_DATA_LOSS"


class DataLoss(RuntimeError):
    """A downgrade would drop rows and was not told it may."""


def guard_downgrade(connection, revision: str, counts: dict[str, str]) -> None:
    """Refuses a downgrade step that would drop rows: when a query of ``counts`` (what it
    would drop: SQL counting those rows) finds some, unless ACLDSS_ALLOW_DATA_LOSS=1 or
    ``alembic -x allow_data_loss=1``.  Called first, so the step has done nothing.  On
    PostgreSQL the whole downgrade is one transaction, undone; on SQLite alembic commits each
    step, so the (lossless) steps above this one stay done, and ``acldss migrate`` takes the
    database back up.  The migrations import this from here: a module in migrations/versions
    would be read as a revision."""
    from alembic import context

    lost = {what: n for what, query in counts.items() if (n := connection.scalar(text(query)))}
    allowed = (os.environ.get(ALLOW_DATA_LOSS) == "1"
               or context.get_x_argument(as_dictionary=True).get("allow_data_loss") == "1")
    if lost and not allowed:
        rows = "; ".join(f"{what}: {n} rows" for what, n in lost.items())
        raise DataLoss(f"downgrading revision {revision} would drop {rows}, so the downgrade stops before it, "
                       f"nothing dropped. To drop them, run it again with {ALLOW_DATA_LOSS}=1 "
                       "(or alembic -x allow_data_loss=1)")


def keep_aside(connection, table: str, where: str = "1 = 1") -> None:
    """Copies ``table``'s rows matching ``where``, if any, into ``<table>_kept`` (made on first
    use) before a downgrade drops them: migration 0009 brings them back on the way up."""
    if not connection.scalar(text(f"SELECT count(*) FROM {table} WHERE {where}")):
        return
    kept = f"{table}_kept"
    verb = f"INSERT INTO {kept} SELECT" if inspect(connection).has_table(kept) else f"CREATE TABLE {kept} AS SELECT"
    connection.execute(text(f"{verb} * FROM {table} WHERE {where}"))
