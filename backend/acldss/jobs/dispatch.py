"""The outbox between the jobs table and the queue.  A job is created, retried or re-queued
with ``dispatch_pending`` set, in the same transaction as its row; only the dispatcher puts
jobs on the queue, and clears the mark once the queue has taken the message.  A crash or an
unreachable queue between the commit and the enqueue therefore delays a job, never loses
it; a message enqueued twice is harmless, since only one worker can claim the row
(``state.claim``).

The dispatcher also decides the order: it keeps at most ``dispatch_ahead`` jobs waiting on
the queue and fills each free place with the oldest due job of the user who has the fewest
jobs in flight (waiting on the queue or running), never more than ``user_max_running`` of
one user.  A 1,000-patient batch thus waits behind nobody and holds nobody up: another
user's calibration takes the next free place.
"""

from __future__ import annotations

import logging
from datetime import timedelta

from sqlalchemy import func, select, update

from ..config import settings
from ..db.models import Job, JobStatus, now
from ..db.session import new_session

log = logging.getLogger("acldss.jobs")
LOST_AFTER_S = 10.0  # a dispatched job the queue no longer holds, unclaimed this long, was lost


def _due(t):
    return (Job.status == JobStatus.QUEUED) & Job.dispatch_pending & (Job.not_before.is_(None) | (Job.not_before <= t))


def _in_flight():
    return (Job.status == JobStatus.RUNNING) | ((Job.status == JobStatus.QUEUED) & ~Job.dispatch_pending)


def choose(session, t) -> list[str]:
    """The jobs to put on the queue now, in order: least-loaded user first."""
    config = settings()
    waiting = session.scalar(select(func.count()).select_from(Job).where(
        (Job.status == JobStatus.QUEUED) & ~Job.dispatch_pending))
    room = config.dispatch_ahead - int(waiting)
    if room <= 0:
        return []
    load = {owner: 0 for owner in session.scalars(select(Job.owner_id).where(_due(t)).group_by(Job.owner_id))}
    for owner, count in session.execute(select(Job.owner_id, func.count()).where(_in_flight())
                                        .group_by(Job.owner_id)):
        if owner in load:
            load[owner] = count
    oldest: dict[int, list[str]] = {}
    picks = []
    while room > 0 and load:
        owner = min(load, key=lambda o: (load[o], o))
        if load[owner] >= config.user_max_running:
            del load[owner]
            continue
        if owner not in oldest:
            oldest[owner] = list(session.scalars(select(Job.id).where(_due(t), Job.owner_id == owner)
                                                 .order_by(Job.created_at, Job.id).limit(room)))[::-1]
        if not oldest[owner]:
            del load[owner]
            continue
        picks.append(oldest[owner].pop())
        load[owner] += 1
        room -= 1
    return picks


def dispatch(enqueue) -> int:
    """Put the chosen jobs on the queue (``enqueue(job_id)``) and clear their marks; a queue
    error stops the round and leaves the rest marked for the next.  Returns how many went."""
    with new_session() as session, session.begin():
        t = now()
        picks = choose(session, t)
        if not picks:
            return 0
        jobs = session.scalars(select(Job).where(Job.id.in_(picks), _due(t)).with_for_update(skip_locked=True)).all()
        order = {job_id: i for i, job_id in enumerate(picks)}
        sent = 0
        for job in sorted(jobs, key=lambda j: order[j.id]):
            try:
                enqueue(job.id)
            except Exception as err:  # noqa: BLE001 - whatever the queue's client raises: try next round
                log.warning("dispatch: the queue refused job %s (%s); it stays marked", job.id, type(err).__name__)
                break
            job.dispatch_pending, job.dispatched_at = False, t
            sent += 1
        return sent


def recover_lost(queue_empty: bool) -> int:
    """Dispatched jobs the queue lost (an emptied or replaced Redis, a queue file removed):
    marked again when the queue holds nothing yet they stay unclaimed."""
    if not queue_empty:
        return 0
    with new_session() as session, session.begin():
        stale = now() - timedelta(seconds=LOST_AFTER_S)
        result = session.execute(update(Job).where(Job.status == JobStatus.QUEUED, ~Job.dispatch_pending,
                                                   Job.dispatched_at < stale)
                                 .values(dispatch_pending=True, message="re-dispatched: the queue lost it"))
        if result.rowcount:
            log.warning("re-dispatching %d job(s) the queue lost", result.rowcount)
        return result.rowcount
