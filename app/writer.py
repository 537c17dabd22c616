"""Group commit for the stroke endpoint: one thread per server process stores the strokes,
as many per transaction as have arrived while the previous transaction ran.

Why: strokes are the one endpoint that gets a steady stream of writes (every participant,
every few seconds, all at once at the end of a clip). Run in FastAPI's thread pool, each stroke
took its own SQLite write lock, and threads that lost the race slept in SQLite's busy handler
(1, 2, 5, 10, ... ms back-off): the stroke p99 at 200 participants was 50-450 ms while the
handler itself costs 1.3 ms (benchmarks/server_load.py). One writer thread never contends
with itself, and a batch shares one BEGIN/COMMIT.

Nothing is lost by batching: a request is answered only after the transaction that holds its
stroke has committed, so an acknowledged stroke is in the database, and a failed commit
answers every stroke of the batch with an error that the browser retries. Each job runs in its
own SAVEPOINT, so one refused stroke (unknown view, another participant's cookie) does not
undo the others. Idempotency stays with the database (INSERT ... ON CONFLICT DO NOTHING), so
several processes or machines still share one database; the queue holds only requests in
flight, never state.
"""

from __future__ import annotations

import asyncio
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Generic, TypeVar

from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker

T = TypeVar("T")


#: How often a batch that lost a deadlock runs again before its jobs get the error.
RETRIES = 3


def _lost_a_race(exc: BaseException | None) -> bool:
    """A deadlock or serialization failure (PostgreSQL's SQLSTATE 40P01 / 40001): the
    transaction was aborted to break a cycle of waits, and running it again succeeds."""
    code = getattr(getattr(exc, "orig", None), "sqlstate", None)
    return isinstance(exc, DBAPIError) and code in ("40P01", "40001")


class _Job(Generic[T]):
    __slots__ = ("work", "future")

    def __init__(self, work: Callable[[Session], T]) -> None:
        self.work = work
        self.future: Future[T] = Future()


class BatchWriter:
    """Runs `work(session)` jobs on one thread, up to `max_batch` per transaction. The thread
    starts with the first job (so an app that is never served starts none) and stops on
    `close()` after finishing what was queued."""

    def __init__(self, sessions: sessionmaker[Session], max_batch: int = 64) -> None:
        self._sessions = sessions
        self._max_batch = max_batch
        self._queue: queue.SimpleQueue[_Job | None] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    async def run(self, work: Callable[[Session], T]) -> T:
        """Queue `work` and wait, without blocking the event loop, until its transaction has
        committed; its exception (an HTTPException, say) is raised here."""
        job = _Job(work)
        self._start()
        self._queue.put(job)
        return await asyncio.wrap_future(job.future)

    @property
    def backlog(self) -> int:
        """Jobs queued and not yet taken by the writer's thread (the tests wait on it)."""
        return self._queue.qsize()

    def _start(self) -> None:
        if self._thread is None:
            with self._lock:
                if self._thread is None:
                    self._thread = threading.Thread(target=self._loop, name="legible-writer",
                                                    daemon=True)
                    self._thread.start()

    def close(self) -> None:
        with self._lock:
            if self._thread is not None:
                self._queue.put(None)
                self._thread.join()
                self._thread = None

    def _run(self, batch: list[_Job]) -> list[tuple[object, BaseException | None]]:
        """Each job in its own SAVEPOINT of one transaction, then the commit."""
        outcomes: list[tuple[object, BaseException | None]] = []
        try:
            with self._sessions() as session:
                for job in batch:
                    try:
                        with session.begin_nested():
                            result = job.work(session)
                    except Exception as exc:  # this job's refusal; the batch goes on
                        if _lost_a_race(exc):
                            raise  # the transaction is aborted: the batch runs again
                        outcomes.append((None, exc))
                    else:
                        outcomes.append((result, None))
                session.commit()
        except Exception as exc:  # the commit failed: nothing of the batch is stored
            outcomes = [(None, exc)] * len(batch)
        return outcomes

    def _loop(self) -> None:
        while True:
            job = self._queue.get()
            if job is None:
                return
            batch = [job]
            stop = False
            while len(batch) < self._max_batch:
                try:
                    more = self._queue.get_nowait()
                except queue.Empty:
                    break
                if more is None:
                    stop = True
                    break
                batch.append(more)
            self._commit(batch)
            if stop:
                return

    def _commit(self, batch: list[_Job]) -> None:
        """Run and commit one batch, then settle each job's future once. A job whose request
        was dropped meanwhile (its future cancelled) is still stored: the browser had no
        answer, so it retries, and the retry finds the stroke stored. A batch that lost a
        deadlock (PostgreSQL aborts one of two transactions that wait for each other's row
        locks: two workers' batches holding strokes of the same participants) runs again,
        up to `RETRIES` times, rather than answering its strokes with errors."""
        waiting = [job.future.set_running_or_notify_cancel() for job in batch]
        for attempt in range(RETRIES + 1):
            outcomes = self._run(batch)
            if attempt == RETRIES or not any(_lost_a_race(e) for _, e in outcomes):
                break
        for job, wanted, (result, error) in zip(batch, waiting, outcomes):
            if not wanted:
                continue
            if error is None:
                job.future.set_result(result)
            else:
                job.future.set_exception(error)
