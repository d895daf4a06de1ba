"""Request and response shapes.  Patient data, examination tests, MRI lengths and plan options
are the engine's own schemas (``calibration.inputs``, ``planning.candidates``)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Generic, Literal, TypeVar, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationInfo,
    computed_field,
    create_model,
    model_validator,
)

from ..calibration.inputs import EXAM_TEST_SCHEMAS, ExamTest, LachmanTest, MriLengths, PatientIn
from ..db.accounts import MIN_PASSWORD_LENGTH, password_problem
from ..db.models import JobKind, JobStatus, Outcome, Role, as_utc
from ..planning.candidates import PlanOptions
from ..protocols.lachman import DEFAULT_FORCES_N
from ..reports.batch import ReportRow

T = TypeVar("T")


def _in_utc(moment: datetime) -> datetime:
    """SQLite hands back naive moments (written in UTC), PostgreSQL its session's zone."""
    return as_utc(moment).astimezone(UTC)


# every moment the API sends is in UTC with its offset (RFC 3339)
Moment = Annotated[datetime, AfterValidator(_in_utc)]

ERRORS = {400: "the body could not be read as the declared content type (not UTF-8 JSON, or not a form)",
          401: "not logged in, or the token is unknown, expired or revoked, or its user disabled",
          403: "forbidden: only an admin may do this, or the current password is wrong, or the password must be "
               "changed before a log-in (POST /api/v1/auth/password-change)",
          404: "no such resource, or not yours (so its existence does not leak)",
          409: "the request conflicts with the resource's state", 413: "the request body is too large",
          429: "too many attempts, or too many jobs of yours queued or running: wait the Retry-After header's "
               "seconds",
          503: "the database is unavailable: retry after the Retry-After header's seconds"}


class ErrorOut(BaseModel):
    detail: str | list[dict]


def errors(*codes: int) -> dict:
    """OpenAPI ``responses`` for the error codes a route can answer, with their shape."""
    return {code: {"model": ErrorOut, "description": ERRORS[code]} for code in codes}


class Health(BaseModel):
    status: str


class Readiness(BaseModel):
    database: bool
    queue: bool

    @computed_field
    @property
    def status(self) -> str:
        return "ready" if self.database and self.queue else "not ready"


class PatientOut(BaseModel):
    id: int
    code: str
    birth_year: int
    sex: str
    height_m: float
    mass_kg: float
    injured_side: str
    created_at: Moment
    updated_at: Moment


class LachmanTestOut(LachmanTest):
    id: int


def _stored(schema):
    return create_model(f"Stored{schema.__name__}", __base__=schema, id=(int, ...))


# a stored test: its kind's fields and its id
ExamTestOut = Annotated[Union[tuple(_stored(s) for s in EXAM_TEST_SCHEMAS.values())],  # noqa: UP007
                        Field(discriminator="kind")]


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    offset: int
    limit: int


class JobCreated(BaseModel):
    job_id: str
    status_url: str


class JobOut(BaseModel):
    id: str
    kind: JobKind
    status: JobStatus
    progress: float
    message: str
    queue_position: int | None
    attempts: int
    error: str | None
    result_url: str | None
    patient_id: int | None
    created_at: Moment
    finished_at: Moment | None


class JobListItem(BaseModel):
    """One of a patient's jobs of a kind, in a list: where its result is once it has one."""

    job_id: str
    status: JobStatus
    created_at: Moment
    finished_at: Moment | None
    result_url: str | None


class ModelOut(BaseModel):
    content_hash: str
    kind: str  # generic, calibrated, intact_twin
    patient_id: int | None
    job_id: str | None = None
    created_at: Moment | None = None
    url: str


class ViewerLink(BaseModel):
    url: str = Field(description="absolute: the viewer has an origin of its own (ACLDSS_VIEWER_ORIGIN)")
    expires_in_s: int


class BatchRowOut(ReportRow):
    job_id: str
    pdf_url: str | None = None


class BatchOut(BaseModel):
    batch_id: str
    patients: int
    finished: int
    done: bool
    rows: list[BatchRowOut]
    summary_csv_url: str


class CalibrationRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    starts: Annotated[int, Field(ge=1, le=64)] = 8
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0  # numpy's seed range


# simulations one request may ask for (a batch: patients x candidates; a plan under
# uncertainty: (samples + 1) x candidates): 20,000 is ten full
# 2,000-candidate plans or 277 patients of the default sweep (72), a day's work for a few
# workers; a larger study is several batches, so no one request holds the queue for days
MAX_REQUEST_SIMULATIONS = 20_000


class PlanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    options: PlanOptions = Field(default_factory=PlanOptions)
    calibration_job_id: str | None = Field(default=None, description="default: the latest calibration")
    uncertainty: Annotated[int, Field(ge=2, le=64)] | None = Field(
        default=None, description="also plan over this many knees drawn from the calibration's posterior: each "
                                  "candidate's p_best, rank_interval and laxity_interval_mm (each sample is a plan)")

    @model_validator(mode="after")
    def _bounded(self):
        plans = 1 + (self.uncertainty or 0)
        if (total := plans * self.options.count()) > MAX_REQUEST_SIMULATIONS:
            raise ValueError(f"uncertainty: {plans} plans x {self.options.count()} candidates = {total} simulations; "
                             f"at most {MAX_REQUEST_SIMULATIONS} in one request")
        return self


class LachmanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    flexion_deg: Annotated[float, Field(ge=0.0, le=120.0)] = 25.0
    forces_n: Annotated[list[Annotated[float, Field(ge=0.0, le=500.0)]], Field(min_length=1, max_length=20)] = list(
        DEFAULT_FORCES_N)
    model: Literal["calibrated", "intact_twin", "generic"] = "calibrated"


Password = Annotated[str, Field(min_length=MIN_PASSWORD_LENGTH, max_length=256,
                                description="at least 12 characters, and not one of the most common passwords")]


def _usable(password: str) -> str:
    if (problem := password_problem(password)) is not None:
        raise ValueError(problem)
    return password


Username = Annotated[str, Field(min_length=3, max_length=64, pattern=r"^[A-Za-z0-9._-]+$")]


class UserIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    username: Username
    password: Annotated[Password, AfterValidator(_usable)]
    role: Role = Role.CLINICIAN
    must_change_password: bool = Field(
        False, description="the user must choose a new password before their first log-in (POST "
                           "/api/v1/auth/password-change): for an account whose first password an admin chose")


class UserOut(BaseModel):
    id: int
    username: str
    role: Role
    disabled: bool
    must_change_password: bool = False
    created_at: Moment | None = None


class UserPatch(BaseModel):
    """What an admin changes about a user: disabling refuses every token of theirs at once;
    a forced password change ends their log-ins and refuses the next until they choose a
    new password."""

    model_config = ConfigDict(extra="forbid")
    disabled: bool | None = None
    must_change_password: bool | None = None

    @model_validator(mode="after")
    def _changes_something(self):
        if self.disabled is None and self.must_change_password is None:
            raise ValueError("give disabled, must_change_password or both")
        return self


def _differs(new_password: str, info: ValidationInfo) -> str:
    if new_password == info.data.get("current_password"):
        raise ValueError("must differ from the current password")
    return new_password


class PasswordChange(BaseModel):
    model_config = ConfigDict(extra="forbid")
    current_password: Annotated[str, Field(max_length=256)]
    new_password: Annotated[Password, AfterValidator(_usable), AfterValidator(_differs)]


class PasswordChangeAtLogin(PasswordChange):
    """A new password chosen with the current one instead of a token: the way in for a user
    whose password an admin requires changed (their log-in is refused until then)."""

    username: Annotated[str, Field(max_length=64)]


AuditAction = Literal["read", "create", "update", "delete"]


class AuditOut(BaseModel):
    """One audit row: who (the account, and the username as typed at a refused log-in), did
    what to which object, when, and whether it was refused."""

    id: int
    at: Moment
    user_id: int | None
    username: str | None  # the account's
    typed_username: str | None  # as typed at a log-in or password change that was refused
    action: AuditAction
    resource: str
    resource_id: str | None
    patient_id: int | None
    outcome: Outcome
    address: str | None


class TokenOut(BaseModel):
    access_token: str
    token_type: str = "bearer"


class ApiKeyIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Annotated[str, Field(min_length=1, max_length=64)]


class ApiKeyOut(BaseModel):
    """An API key as listed: never the key itself, which is shown once when made."""

    id: int
    name: str | None
    created_at: Moment
    last_used_at: Moment | None
    expires_at: Moment | None


class ApiKeyCreated(TokenOut):
    id: int
    name: str
    expires_at: Moment


class PatientRecord(PatientIn):
    """One patient of a batch, as in a batch folder's JSON file: the patient's fields (the
    same schema as ``POST /patients``), ``mri``, ``lachman_tests`` and any other ``tests``
    of the examination (the exam file's)."""

    mri: MriLengths | None = None
    lachman_tests: Annotated[list[LachmanTest], Field(max_length=10)] = []
    tests: Annotated[list[ExamTest], Field(max_length=40)] = []

    @model_validator(mode="after")
    def _has_injured(self):
        if not any(t.knee == "injured" for t in self.lachman_tests) and \
                not any(t.knee == "injured" and t.protocol.pulls_anterior for t in self.tests):
            raise ValueError("lachman_tests: no Lachman or anterior drawer of the injured knee: the calibration "
                             "needs one")
        return self


class ReportBatchRequest(BaseModel):
    """Patients, each of which becomes its own job (so more workers finish sooner), all
    planned with the same options; patients x candidates at most 20,000."""

    model_config = ConfigDict(extra="forbid")
    patients: Annotated[list[PatientRecord], Field(min_length=1, max_length=1000)]
    starts: Annotated[int, Field(ge=1, le=64)] = 8
    options: PlanOptions = Field(default_factory=PlanOptions)

    @model_validator(mode="after")
    def _bounded(self):
        if (total := len(self.patients) * self.options.count()) > MAX_REQUEST_SIMULATIONS:
            raise ValueError(f"patients x candidates: {len(self.patients)} x {self.options.count()} = {total} "
                             f"simulations; at most {MAX_REQUEST_SIMULATIONS} in one batch")
        return self
