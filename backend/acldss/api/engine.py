"""Engine work the API answers itself (a what-if on a finished plan): in one engine
process beside the API process, so the event loop and every other request never wait on
a simulation, and so the plan's knees, compiled once, stay warm there between requests
(a dragged tunnel asks again every few hundred milliseconds).

The engine process starts with the first what-if (from a fork server: the API process
runs threads) and keeps the knees of the last PLANS_KEPT plans it was asked about.
"""

from __future__ import annotations

import asyncio
import threading
from collections import OrderedDict
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from ..knee.model import KneeModel, compile_model
from ..knee.schema import loads_spec
from ..parallel import process_context
from ..planning.candidates import Candidate
from ..planning.explore import WhatIfCandidate, what_if
from ..planning.result import Curves

PLANS_KEPT = 8
_pool: ProcessPoolExecutor | None = None
_pool_lock = threading.Lock()
_knees: OrderedDict[str, tuple[KneeModel, KneeModel]] = OrderedDict()  # in the engine process


def _knees_of(plan_id: str, knees: dict[str, str]) -> tuple[KneeModel, KneeModel]:
    if plan_id not in _knees:
        _knees[plan_id] = (compile_model(loads_spec(knees["injured"])), compile_model(loads_spec(knees["intact"])))
        while len(_knees) > PLANS_KEPT:
            _knees.popitem(last=False)
    _knees.move_to_end(plan_id)
    return _knees[plan_id]


def _what_if(plan_id: str, knees: dict[str, str], reference: Curves, flexion_deg: float,
             candidate: Candidate) -> WhatIfCandidate | str:
    """In the engine process: the candidate on the plan's knees, or why it failed."""
    injured, intact = _knees_of(plan_id, knees)
    result = what_if(injured, intact, [candidate], flexion_deg, reference=reference)
    return result.candidates[0] if result.candidates else result.failed[0].error


def _engine(broken: ProcessPoolExecutor | None = None) -> ProcessPoolExecutor:
    """The engine process's pool; a new one in place of ``broken`` (its process died)."""
    global _pool
    with _pool_lock:
        if _pool is None or _pool is broken:
            if _pool is not None:
                _pool.shutdown(wait=False, cancel_futures=True)
            _pool = ProcessPoolExecutor(1, mp_context=process_context())
        return _pool


async def what_if_on_plan(plan_id: str, knees: dict[str, str], reference: Curves, flexion_deg: float,
                          candidate: Candidate) -> WhatIfCandidate | str:
    """In the engine process; where that process has died (killed, out of memory), once
    more in a new one, whose first answer compiles the plan's knees again."""
    loop = asyncio.get_running_loop()
    pool = _engine()
    try:
        return await loop.run_in_executor(pool, _what_if, plan_id, knees, reference, flexion_deg, candidate)
    except BrokenProcessPool:
        return await loop.run_in_executor(_engine(broken=pool), _what_if, plan_id, knees, reference, flexion_deg,
                                          candidate)
