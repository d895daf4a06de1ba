"""What-if on a finished plan: one tunnel position simulated on the plan's knees and judged
against its intact twin exactly as the plan judged its grid (``planning.explore``), in
the API's engine process (``api.engine``), for a surgeon moving a tunnel: one position per
request, or a websocket for dragging, on which the newest position always wins; and the
map the tunnel is dragged on (``planning.footprint``)."""

from __future__ import annotations

import asyncio
import threading
from collections import OrderedDict

from fastapi import APIRouter, HTTPException, Response, WebSocket, WebSocketDisconnect, status
from pydantic import ValidationError

from ...db.models import JobKind
from ...db.session import new_session
from ...knee.schema import loads_spec
from ...planning.explore import OptimiseRequest, Position, WhatIfCandidate
from ...planning.footprint import FootprintMap, footprint_map
from ...planning.result import Curves
from ..deps import CurrentUser, IdempotencyKey, SessionDep, audit, credential, finished_plan
from ..engine import what_if_on_plan
from ..results import stored_data
from ..schemas import JobCreated, errors
from ..submit import start_job

router = APIRouter(prefix="/api/v1/patients", tags=["plans"])
PLANS_KEPT = 16
# plan job id -> (knees, the intact twin's curves, Lachman flexion): read from the stored
# plan once, not its thousands of numbers again for every position of a drag
_plans: OrderedDict[str, tuple[dict, Curves, float]] = OrderedDict()
_lock = threading.Lock()


def plan_parts(session, job_id: str) -> tuple[dict, Curves, float]:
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


@router.get("/{patient_id}/plans/{job_id}/footprint-map", response_model=FootprintMap,
            responses={404: {"description": "no finished plan of this patient with this id"}})
async def plan_footprint_map(patient_id: int, job_id: str, user: CurrentUser, session: SessionDep):
    """The tibial plateau seen from above around the native ACL footprint, in the plan's
    offsets (anterior, lateral mm), for drawing and dragging the tunnel on."""
    finished_plan(session, user, patient_id, job_id)
    knees, _, _ = plan_parts(session, job_id)
    audit(session, user, "read", "plan_footprint_map", job_id, patient_id)
    return footprint_map(loads_spec(knees["intact"]))


@router.post("/{patient_id}/plans/{job_id}/what-if", response_model=WhatIfCandidate,
             responses={404: {"description": "no finished plan of this patient with this id"},
                        422: {"description": "the position is invalid, or the graft cannot be placed there"}})
async def plan_what_if(patient_id: int, job_id: str, body: Position, user: CurrentUser, session: SessionDep):
    """The candidate at ``body``'s position, as the plan would have scored it (its rank
    among the what-if alone: 1)."""
    finished_plan(session, user, patient_id, job_id)
    knees, reference, flexion = plan_parts(session, job_id)
    audit(session, user, "read", "plan_what_if", job_id, patient_id)
    session.commit()  # the audit row written and the transaction ended before the engine's wait
    result = await what_if_on_plan(job_id, knees, reference, flexion, body.candidate())
    if isinstance(result, str):
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_ENTITY,
                            [{"loc": ["body", "tibial_offset_mm"], "msg": result, "type": "value_error"}])
    return result


@router.post("/{patient_id}/plans/{job_id}/optimise", response_model=JobCreated, status_code=202,
             responses=errors(404, 429))
async def plan_optimise(patient_id: int, job_id: str, response: Response, user: CurrentUser, session: SessionDep,
                        body: OptimiseRequest | None = None, idempotency_key: IdempotencyKey = None):
    """A job: the tunnel position minimising the plan's criterion on the plan's knees
    (nlopt over the tibial, optionally femoral, position); its result at the job's
    ``result_url``: ``best``, ``evaluations``, ``elapsed_s`` and the region within 5 % of the
    optimum in both conventions."""
    finished_plan(session, user, patient_id, job_id)
    knees, _, flexion = plan_parts(session, job_id)
    inputs = {"patient_id": patient_id, "plan_job_id": job_id, "request": (body or OptimiseRequest()).model_dump(mode="json"),
              "flexion_deg": flexion, "injured_model": knees["injured"], "intact_model": knees["intact"]}
    return start_job(session, user, JobKind.OPTIMISE, patient_id, inputs, idempotency_key, response)


WS_POLICY_VIOLATION = 1008  # RFC 6455: the client broke the protocol's rules (no credential, no plan)


async def _authorised(websocket: WebSocket, patient_id: int, job_id: str):
    """The first message carries the bearer token (a browser's WebSocket sends no headers);
    the user must own the patient, and the plan be finished.  The plan's parts, or None
    with the socket closed saying why."""
    try:
        first = await asyncio.wait_for(websocket.receive_json(), timeout=10.0)
        token = first.get("token") if isinstance(first, dict) else None
        with new_session() as session:
            user = await credential(token, session)
            finished_plan(session, user, patient_id, job_id)
            parts = plan_parts(session, job_id)
            audit(session, user, "read", "plan_what_if_live", job_id, patient_id)
            session.commit()
        return parts
    except HTTPException as refused:
        await websocket.close(WS_POLICY_VIOLATION, str(refused.detail)[:120])
    except (TimeoutError, ValueError):  # no first message, or not JSON
        await websocket.close(WS_POLICY_VIOLATION, "send {\"token\": ...} first")
    return None


@router.websocket("/{patient_id}/plans/{job_id}/what-if/live")
async def plan_what_if_live(websocket: WebSocket, patient_id: int, job_id: str):
    """Dragging a tunnel: after ``{"token": ...}``, each message ``{"seq": n, "position":
    {...what-if body...}}`` is answered ``{"seq": n, "candidate": {...}}`` or ``{"seq": n,
    "error": "..."}``.  Positions that arrive while one is being simulated replace each
    other: only the newest is simulated next, so the answer follows the hand, not a backlog."""
    await websocket.accept()
    parts = await _authorised(websocket, patient_id, job_id)
    if parts is None:
        return
    knees, reference, flexion = parts
    newest: list[dict] = []
    arrived = asyncio.Event()

    async def receive() -> None:
        while True:
            message = await websocket.receive_json()
            newest[:] = [message]
            arrived.set()

    receiving = asyncio.create_task(receive())
    try:
        while True:
            waiting = asyncio.create_task(arrived.wait())
            done, _ = await asyncio.wait({waiting, receiving}, return_when=asyncio.FIRST_COMPLETED)
            if receiving in done:
                waiting.cancel()
                return  # the client left (or sent what is not JSON)
            arrived.clear()
            message = newest.pop()
            await websocket.send_json(await _answer(message, job_id, knees, reference, flexion))
    except WebSocketDisconnect:
        return
    finally:
        receiving.cancel()


async def _answer(message, job_id: str, knees, reference, flexion) -> dict:
    seq = message.get("seq") if isinstance(message, dict) else None
    try:
        position = Position.model_validate(message.get("position") if isinstance(message, dict) else None)
    except ValidationError as err:
        return {"seq": seq, "error": "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in err.errors())}
    result = await what_if_on_plan(job_id, knees, reference, flexion, position.candidate())
    if isinstance(result, str):
        return {"seq": seq, "error": result}
    return {"seq": seq, "candidate": result.model_dump(mode="json")}
