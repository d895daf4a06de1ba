"""Stored job results as the API returns them.

A result was dumped from its engine model (``PlanResult``, ``CalibrationSummary``, ...)
when the job finished, so it is sent as stored, without validating a plan's thousands of
numbers again on every read; the route's ``response_model`` documents the shape."""

from __future__ import annotations

from fastapi.responses import JSONResponse
from sqlalchemy import select
from sqlalchemy.orm import Session

from ..calibration import CalibrationSummary
from ..db.models import Result
from ..planning.explore import Optimum
from ..planning.result import PlanResult
from ..protocols.lachman import LachmanResult
from ..reports.batch import ReportJobResult

JobResult = CalibrationSummary | PlanResult | LachmanResult | ReportJobResult | Optimum


def stored_data(session: Session, job_id: str) -> dict:
    return session.scalar(select(Result.data).where(Result.job_id == job_id))


def stored_result(session: Session, job_id: str) -> JSONResponse:
    return JSONResponse(stored_data(session, job_id))
