"""Request and response shapes.  Patient data, Lachman tests, MRI lengths and plan options
are the engine's own schemas (``calibration.inputs``, ``planning.candidates``)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Generic, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, computed_field

from ..calibration.inputs import LachmanTest
from ..db.models import JobKind, JobStatus, Role
from ..planning.candidates import PlanOptions
from ..protocols.lachman import DEFAULT_FORCES_N
from ..reports.batch import ReportRow

T = TypeVar("T")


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
    created_at: datetime
    updated_at: datetime


class LachmanTestOut(LachmanTest):
    id: int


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
    created_at: datetime
    finished_at: datetime | None


class JobListItem(BaseModel):
    """One of a patient's jobs of a kind, in a list: where its result is once it has one."""

    job_id: str
    status: JobStatus
    created_at: datetime
    finished_at: datetime | None
    result_url: str | None


class ModelOut(BaseModel):
    content_hash: str
    kind: str  # generic, calibrated, intact_twin
    patient_id: int | None
    job_id: str | None = None
    created_at: datetime | None = None
    url: str


class ViewerLink(BaseModel):
    url: str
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
    seed: Annotated[int, Field(ge=0)] = 0


class PlanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    options: PlanOptions = Field(default_factory=PlanOptions)
    calibration_job_id: str | None = Field(default=None, description="default: the latest calibration")


class LachmanRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    flexion_deg: Annotated[float, Field(ge=0.0, le=120.0)] = 25.0
    forces_n: Annotated[list[Annotated[float, Field(ge=0.0, le=500.0)]], Field(min_length=1, max_length=20)] = list(
        DEFAULT_FORCES_N)
    model: Literal["calibrated", "intact_twin", "generic"] = "calibrated"


class UserIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    username: Annotated[str, Field(min_length=3, max_length=64, pattern=r"^[A-Za-z0-9._-]+$")]
    password: Annotated[str, Field(min_length=8, max_length=256)]
    role: Role = Role.CLINICIAN


class UserOut(BaseModel):
    id: int
    username: str
    role: Role


class TokenOut(BaseModel):
    access_token: str
    token_type: str = "bearer"


class ApiKeyIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Annotated[str, Field(min_length=1, max_length=64)]


class ReportBatchRequest(BaseModel):
    """Patients as in a batch folder's JSON files: the patient's fields, ``mri`` and
    ``lachman_tests``.  Each one becomes its own job, so more workers finish sooner."""

    model_config = ConfigDict(extra="forbid")
    patients: Annotated[list[dict], Field(min_length=1, max_length=1000)]
    starts: Annotated[int, Field(ge=1, le=64)] = 8
    options: PlanOptions = Field(default_factory=PlanOptions)
