"""The audit log for admins: its rows filtered by user, patient, action, resource, outcome and
time, newest first, as pages of JSON or as one CSV file.  Reading it is itself audited."""

from __future__ import annotations

import csv
import io
from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, Depends, Query
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response
from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session

from ...db.models import AuditEntry, Outcome, User
from ..deps import MAX_ID, Caller, PageDep, SessionDep, admin_of, audit
from ..schemas import AuditAction, AuditOut, Page, errors

router = APIRouter(prefix="/api/v1/audit", tags=["audit"])
AdminDep = Annotated[Caller, Depends(admin_of("audit_log"))]
MAX_EXPORT_ROWS = 100_000  # some 15 MB of CSV; a longer stretch is exported in parts (since, until)
COLUMNS = ["id", "at", "user_id", "username", "typed_username", "action", "resource", "resource_id", "patient_id",
           "outcome", "address"]
SPREADSHEET_FORMULA = ("=", "+", "-", "@", "\t", "\r")  # a cell a spreadsheet would run (OWASP: CSV injection)


def _utc(moment: datetime | None) -> datetime | None:
    """A moment without an offset is read as UTC, as the log's are written."""
    return moment.replace(tzinfo=UTC) if moment is not None and moment.tzinfo is None else moment


class AuditFilters:
    """The query's filters, each optional; ``since`` and ``until`` (RFC 3339, UTC if no
    offset) bound ``at``, both inclusive."""

    def __init__(self,
                 user_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="the account's id")] = None,
                 patient_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
                 action: AuditAction | None = None,
                 resource: Annotated[str | None, Query(max_length=32, description="e.g. patient, plan, session")] = None,
                 outcome: Outcome | None = None,
                 since: datetime | None = None,
                 until: datetime | None = None):
        self.user_id, self.patient_id, self.action, self.resource, self.outcome = (user_id, patient_id, action,
                                                                                   resource, outcome)
        self.since, self.until = _utc(since), _utc(until)
        if self.since is not None and self.until is not None and self.until < self.since:
            raise RequestValidationError([{"type": "value_error", "loc": ("query", "until"),
                                           "msg": "until is before since", "input": until.isoformat()}])

    def where(self, query: Select) -> Select:
        entry = AuditEntry
        for column, value in ((entry.user_id, self.user_id), (entry.patient_id, self.patient_id),
                              (entry.action, self.action), (entry.resource, self.resource),
                              (entry.outcome, self.outcome)):
            if value is not None:
                query = query.where(column == value)
        if self.since is not None:
            query = query.where(entry.at >= self.since)
        if self.until is not None:
            query = query.where(entry.at <= self.until)
        return query


FiltersDep = Annotated[AuditFilters, Depends()]


def _rows(session: Session, filters: AuditFilters, offset: int, limit: int) -> list[AuditOut]:
    query = filters.where(select(AuditEntry, User.username).outerjoin(User, User.id == AuditEntry.user_id))
    found = session.execute(query.order_by(AuditEntry.id.desc()).offset(offset).limit(limit))
    return [AuditOut(id=e.id, at=e.at, user_id=e.user_id, username=name, typed_username=e.username, action=e.action,
                     resource=e.resource, resource_id=e.resource_id, patient_id=e.patient_id, outcome=e.outcome,
                     address=e.address) for e, name in found]


def _count(session: Session, filters: AuditFilters) -> int:
    return session.scalar(filters.where(select(func.count()).select_from(AuditEntry)))


@router.get("", response_model=Page[AuditOut], responses=errors(403))
def audit_log(filters: FiltersDep, page: PageDep, acting: AdminDep, session: SessionDep):
    """The audit rows that match every filter given, newest first (admins only)."""
    offset, limit = page
    audit(session, acting, "read", "audit_log")
    return Page(items=_rows(session, filters, offset, limit), total=_count(session, filters), offset=offset,
                limit=limit)


def _cell(value) -> str:
    text = "" if value is None else value.isoformat() if isinstance(value, datetime) else str(value)
    return f"'{text}" if text.startswith(SPREADSHEET_FORMULA) else text


@router.get(".csv", response_class=Response, responses={
    200: {"description": "the matching audit rows, newest first, one a line",
          "content": {"text/csv": {"schema": {"type": "string"}}}}, **errors(403)})
def audit_log_csv(filters: FiltersDep, acting: AdminDep, session: SessionDep):
    """The audit rows that match every filter given as a CSV file, newest first, at most
    100,000 (more is refused, 422: export a shorter stretch of time).  Cells a spreadsheet
    would read as a formula (a username typed at a log-in may be anything) start with '."""
    if (total := _count(session, filters)) > MAX_EXPORT_ROWS:
        raise RequestValidationError([{"type": "value_error", "loc": ("query", "since"),
                                       "msg": f"{total} audit rows match; at most {MAX_EXPORT_ROWS} in one export: "
                                              "narrow since and until", "input": None}])
    out = io.StringIO()
    writer = csv.writer(out)
    writer.writerow(COLUMNS)
    for row in _rows(session, filters, 0, MAX_EXPORT_ROWS):
        writer.writerow([_cell(getattr(row, c)) for c in COLUMNS])
    audit(session, acting, "read", "audit_log", "csv")
    return Response(out.getvalue(), media_type="text/csv",
                    headers={"Content-Disposition": 'attachment; filename="acldss-audit.csv"'})
