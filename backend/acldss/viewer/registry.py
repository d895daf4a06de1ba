"""The plan viewers one process runs: one viser server per plan, opened on first use and
kept for the next request, the least recently used stopped beyond ``limit``."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable

from ..planning.result import PlanResult


class ViewerRegistry:
    def __init__(self, limit: int = 6):
        self.limit = limit
        self._viewers: OrderedDict[str, object] = OrderedDict()
        self._lock = threading.Lock()

    def port(self, plan_id: str, load_plan: Callable[[], PlanResult]) -> int:
        """The local port of ``plan_id``'s viewer, started from ``load_plan()`` if none runs."""
        from .app import PlanViewer  # viser is heavy: imported when the first viewer opens

        with self._lock:
            viewer = self._viewers.get(plan_id)
            if viewer is None:
                viewer = self._viewers[plan_id] = PlanViewer(load_plan(), host="127.0.0.1", port=0)
                while len(self._viewers) > self.limit:
                    self._viewers.popitem(last=False)[1].stop()
            self._viewers.move_to_end(plan_id)
            return viewer.port
