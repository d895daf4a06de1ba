"""What-if on a finished plan: one tunnel position simulated on the plan's knees and judged
against its intact twin exactly as the plan judged its grid (``planning.explore``), in
the API's engine process (``api.engine``), for a surgeon moving a tunnel."""

from __future__ import annotations

import threading
from collections import OrderedDict

from fastapi import APIRouter, HTTPException, status

from ...db.models import Job, JobKind, JobStatus
from ...planning.explore import Position, WhatIfCandidate
from ...planning.result import Curves
from ..deps import CurrentUser, SessionDep, audit, owned_patient
from ..engine import what_if_on_plan
from ..results import stored_data

router = APIRouter(prefix="/api/v1/patients", tags=["plans"])
PLANS_KEPT = 16
# plan job id -> (knees, the intact twin's curves, Lachman flexion): read from the stored
# plan once, not its thousands of numbers again for every position of a drag
_plans: OrderedDict[str, tuple[dict, Curves, float]] = OrderedDict()
_lock = threading.Lock()


def _plan_parts(session, job_id: str) -> tuple[dict, Curves, float]:
    with _lock:
        parts = _plans.get(job_id)
    if parts is None:
        data = stored_data(session, job_id)
        parts = (data["knees"], Curves.model_validate(data["reference"]["curves"]),
                 float(data["options"]["lachman_flexion_deg"]))
        with _lock:
            _plans[job_id] = parts
            while len(_plans) > PLANS_KEPT:
                _plans.popitem(last=False)
    return parts


@router.post("/{patient_id}/plans/{job_id}/what-if", response_model=WhatIfCandidate,
             responses={404: {"description": "no finished plan of this patient with this id"},
                        422: {"description": "the position is invalid, or the graft cannot be placed there"}})
async def plan_what_if(patient_id: int, job_id: str, body: Position, user: CurrentUser, session: SessionDep):
    """The candidate at ``body``'s position, as the plan would have scored it (its rank
    among the what-if alone: 1)."""
    owned_patient(session, user, patient_id)
    job = session.get(Job, job_id)
    if job is None or job.patient_id != patient_id or job.kind != JobKind.PLAN or job.status != JobStatus.SUCCEEDED:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no finished plan {job_id} for patient {patient_id}")
    knees, reference, flexion = _plan_parts(session, job_id)
    audit(session, user, "read", "plan_what_if", job_id, patient_id)
    session.commit()  # the audit row written and the transaction ended before the engine's wait
    result = await what_if_on_plan(job_id, knees, reference, flexion, body.candidate())
    if isinstance(result, str):
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_ENTITY,
                            [{"loc": ["body", "tibial_offset_mm"], "msg": result, "type": "value_error"}])
    return result
