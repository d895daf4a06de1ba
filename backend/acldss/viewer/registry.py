"""The plan viewers one process runs: one viser server per plan, opened on first use and
kept for the next request until its last link expires; the least recently used stopped
beyond ``limit``, and a deleted patient's at once."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable
from datetime import UTC, datetime

from ..planning.explore import Optimum
from ..planning.result import PlanResult


class ViewerRegistry:
    def __init__(self, limit: int = 6):
        self.limit = limit
        self._viewers: OrderedDict[str, object] = OrderedDict()
        self._until: dict[str, datetime] = {}  # plan id -> when its last link expires
        self._lock = threading.Lock()

    def port(self, plan_id: str, load_plan: Callable[[], tuple[PlanResult, Optimum | None]], until: datetime) -> int:
        """The local port of ``plan_id``'s viewer, started from ``load_plan()`` (the plan and
        its newest optimise result, if any) if none runs; kept at least ``until`` (the link's
        expiry).  Expired viewers stop first."""
        from .app import PlanViewer  # viser is heavy: imported when the first viewer opens

        with self._lock:
            self._stop(p for p, end in self._until.items() if end < datetime.now(UTC))
            viewer = self._viewers.get(plan_id)
            if viewer is None:
                plan, optimum = load_plan()
                viewer = self._viewers[plan_id] = PlanViewer(plan, host="127.0.0.1", port=0, optimum=optimum)
                while len(self._viewers) > self.limit:
                    self._stop([next(iter(self._viewers))])
            self._viewers.move_to_end(plan_id)
            self._until[plan_id] = max(until, self._until.get(plan_id, until))
            return viewer.port

    def running(self) -> list[str]:
        with self._lock:
            return list(self._viewers)

    def stop(self, plan_ids: Iterable[str]) -> None:
        with self._lock:
            self._stop(plan_ids)

    def _stop(self, plan_ids: Iterable[str]) -> None:
        for plan_id in list(plan_ids):
            viewer = self._viewers.pop(plan_id, None)
            self._until.pop(plan_id, None)
            if viewer is not None:
                viewer.stop()
