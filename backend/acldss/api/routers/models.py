"""Knee models: the generic knee and each patient's calibrated knees, as model files."""

from __future__ import annotations

from functools import lru_cache

from fastapi import APIRouter, HTTPException, Response
from sqlalchemy import select
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from ...db.models import KneeModelRow, Patient, Role
from ...knee.model import load_model
from ...knee.schema import DEFAULT_MODEL
from ..deps import Caller, CurrentUser, SessionDep, audit
from ..schemas import ModelOut, Page, errors

router = APIRouter(prefix="/api/v1/models", tags=["models"])
TOML = "application/toml"
FILE_RESPONSE = {200: {"description": "the model file (TOML, the format of models/knee/generic.toml)",
                       "content": {TOML: {"schema": {"type": "string"}}}}}


@lru_cache(maxsize=4)
def _generic_hash(modified_ns: int) -> str:
    """The generic knee's content hash, compiled once per version of its file."""
    return load_model().content_hash


def generic_hash() -> str:
    return _generic_hash(DEFAULT_MODEL.stat().st_mtime_ns)


def _visible(session: Session, user: Caller):
    query = select(KneeModelRow)
    if user.role != Role.ADMIN:
        query = query.join(Patient, Patient.id == KneeModelRow.patient_id).where(Patient.owner_id == user.id)
    return query


@router.get("", response_model=Page[ModelOut])
async def list_models(user: CurrentUser, session: SessionDep):
    generic = await run_in_threadpool(generic_hash)  # a compile the first time: off the event loop
    items = [ModelOut(content_hash=generic, kind="generic", patient_id=None, url=f"/api/v1/models/{generic}")]
    for row in session.scalars(_visible(session, user).order_by(KneeModelRow.id)).all():
        items.append(ModelOut(content_hash=row.content_hash, kind=row.kind, patient_id=row.patient_id,
                              job_id=row.job_id, created_at=row.created_at, url=f"/api/v1/models/{row.content_hash}"))
    audit(session, user, "read", "models")
    return Page[ModelOut](items=items, total=len(items), offset=0, limit=len(items))


@router.get("/{content_hash}", response_class=Response, responses={**FILE_RESPONSE, **errors(404)})
async def download_model(content_hash: str, user: CurrentUser, session: SessionDep):
    if content_hash == await run_in_threadpool(generic_hash):
        return Response(DEFAULT_MODEL.read_text(), media_type=TOML)
    row = session.scalar(_visible(session, user).where(KneeModelRow.content_hash == content_hash).limit(1))
    if row is None:
        raise HTTPException(404, f"no model {content_hash}")
    audit(session, user, "read", "model", content_hash, row.patient_id)
    return Response(row.spec_toml, media_type=TOML,
                    headers={"Content-Disposition": f'attachment; filename="knee-{content_hash}.toml"'})
