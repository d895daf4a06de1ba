"""A process's descendants, read from Linux's /proc (no process library is a dependency):
``acldss serve`` stops every process it started when it stops, whoever started them
(its worker's job processes, the API processes' engine and fork-server processes)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path


def _parents() -> dict[int, int]:
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            parents[int(stat.parent.name)] = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue  # gone meanwhile
    return parents


def descendants(root: int) -> list[int]:
    """Every living process below ``root``, nearest first."""
    children: dict[int, list[int]] = {}
    for pid, parent in _parents().items():
        children.setdefault(parent, []).append(pid)
    found, frontier = [], [root]
    while frontier:
        frontier = [child for pid in frontier for child in children.get(pid, [])]
        found += frontier
    return found


def alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"  # a zombie has exited; only its parent's wait is missing


def ignores_sigterm(pid: int) -> bool:
    """Whether the process ignores SIGTERM (multiprocessing's resource tracker does: it ends
    when the last process it serves has ended, and serve is one of them)."""
    try:
        for line in (Path("/proc") / str(pid) / "status").read_text().splitlines():
            if line.startswith("SigIgn:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except (OSError, ValueError):
        pass
    return False


def stop_all(pids: list[int], grace_s: float = 10.0) -> None:
    """SIGTERM to each, SIGKILL to whichever is still alive after ``grace_s``; one that
    ignores SIGTERM gets SIGKILL at once (waiting for it would only wait out the grace)."""
    deaf = [pid for pid in pids if ignores_sigterm(pid)]
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL if pid in deaf else signal.SIGTERM)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + grace_s
    while any(alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    for pid in pids:
        if alive(pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
