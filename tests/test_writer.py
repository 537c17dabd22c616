"""The stroke writer (app.writer): many jobs per transaction, each answered on its own, on real
SQLite and PostgreSQL; and the stroke endpoint under concurrent requests through it."""

from __future__ import annotations

import asyncio
import threading
import uuid

import httpx
import pytest
from fastapi import HTTPException
from server_fixtures import circle, client, start, view_of
from sqlalchemy import event, func, select

from app.db import session_factory
from app.main import create_app
from app.models import Decline, Stroke
from app.writer import BatchWriter


def decline_job(study_id: int, fail: bool = False, seen: list | None = None):
    """A job that stores a Decline row (the simplest table), records its session and may
    fail after writing."""
    def work(session):
        if seen is not None:
            seen.append(id(session))
        session.add(Decline(study_id=study_id))
        session.flush()
        if fail:
            raise HTTPException(409, "refused")
        return "ok"
    return work


class Gate:
    """A job that keeps the writer busy until opened, so that the next jobs queue up;
    `held()` returns once the writer's thread is inside it. The tests wait on events and on
    the writer's backlog, never on a sleep."""

    def __init__(self) -> None:
        self.taken, self.opened = threading.Event(), threading.Event()

    def __call__(self, _session):
        self.taken.set()
        self.opened.wait(10)
        return "held"

    async def held(self, writer: BatchWriter) -> asyncio.Future:
        job = asyncio.ensure_future(writer.run(self))
        assert await asyncio.to_thread(self.taken.wait, 10)
        return job


async def backlog_of(writer: BatchWriter, n: int) -> None:
    """Return once `n` jobs wait in the writer's queue (their tasks have run to the put)."""
    for _ in range(10_000):
        if writer.backlog >= n:
            return
        await asyncio.sleep(0)
    raise AssertionError(f"the writer's queue holds {writer.backlog} jobs, not {n}")


async def queued_behind_a_gate(writer: BatchWriter, jobs: list) -> list:
    """Run `jobs` so that they all wait in the queue together, then release them."""
    gate = Gate()
    first = await gate.held(writer)
    rest = [asyncio.ensure_future(writer.run(job)) for job in jobs]
    await backlog_of(writer, len(jobs))
    gate.opened.set()
    return [await first] + list(await asyncio.gather(*rest, return_exceptions=True))


def declines(url: str) -> int:
    with session_factory(url)() as s:
        return s.scalar(select(func.count(Decline.id)))


def test_a_refused_job_does_not_undo_its_batch(settings, study_id):
    writer = BatchWriter(session_factory(settings.database_url))
    seen: list[int] = []
    jobs = [decline_job(study_id, seen=seen), decline_job(study_id, fail=True, seen=seen),
            decline_job(study_id, seen=seen)]
    results = asyncio.run(queued_behind_a_gate(writer, jobs))
    writer.close()
    assert results[0] == "held" and results[1] == results[3] == "ok"
    assert isinstance(results[2], HTTPException) and results[2].status_code == 409
    assert len(set(seen)) == 1  # one session: the three shared one transaction
    assert declines(settings.database_url) == 2  # the refused job's row was rolled back alone


def test_a_failed_commit_answers_every_job_with_the_error(settings, study_id):
    writer = BatchWriter(session_factory(settings.database_url))

    def breaks_the_commit(session):
        def boom(s):
            if not s.in_nested_transaction():  # the batch's COMMIT, not this job's savepoint
                raise RuntimeError("disk full")
        event.listen(session, "before_commit", boom)
        return "ok"

    results = asyncio.run(queued_behind_a_gate(
        writer, [decline_job(study_id), breaks_the_commit, decline_job(study_id)]))
    writer.close()
    assert all(isinstance(r, RuntimeError) for r in results[1:])  # none acknowledged
    assert declines(settings.database_url) == 0  # and none stored


def test_a_dropped_request_is_still_stored_and_the_writer_goes_on(settings, study_id):
    """A client that gives up (its request task cancelled) must not stop the writer."""
    writer = BatchWriter(session_factory(settings.database_url))

    async def main():
        gate = Gate()
        held = await gate.held(writer)
        dropped = asyncio.ensure_future(writer.run(decline_job(study_id)))
        await backlog_of(writer, 1)
        dropped.cancel()
        gate.opened.set()
        await held
        return await asyncio.wait_for(writer.run(decline_job(study_id)), 10)

    assert asyncio.run(main()) == "ok"
    writer.close()
    assert declines(settings.database_url) == 2


def test_close_stores_what_is_queued(settings, study_id):
    writer = BatchWriter(session_factory(settings.database_url), max_batch=4)

    async def main():
        gate = Gate()
        futures = [await gate.held(writer)]
        futures += [asyncio.ensure_future(writer.run(decline_job(study_id))) for _ in range(10)]
        await backlog_of(writer, 10)
        closing = asyncio.get_running_loop().run_in_executor(None, writer.close)
        gate.opened.set()
        await closing
        return await asyncio.gather(*futures)

    assert asyncio.run(main()) == ["held"] + ["ok"] * 10
    assert declines(settings.database_url) == 10


def test_concurrent_strokes_are_stored_once_each(settings, study_id):
    """40 strokes at once through the app, a quarter of them sent twice and one from another
    participant's cookie: every original is acknowledged and stored once, the retries say
    they were stored already, the stranger gets a 404 (as for a key that does not exist)."""
    # 51 requests at once from one address: more than a client may queue (app/limits.py)
    app = create_app(settings.model_copy(update={"client_max_queued": 100}))
    owner, stranger = client(settings), client(settings)
    view = view_of(start(owner, pid="A").text)
    start(stranger, pid="B")
    gx, gy = view["goals"][1]
    bodies = [{"uuid": str(uuid.uuid4()), "points": circle(gx, gy, t0=0.1 * k, t1=0.1 * k + 0.3),
               "display": [view["width"], view["height"]]} for k in range(40)]

    async def main():
        url = f"/api/views/{view['key']}/strokes"
        transport = httpx.ASGITransport(app=app)
        async with (httpx.AsyncClient(transport=transport, base_url="http://testserver",
                                      cookies=dict(owner.cookies)) as a,
                    httpx.AsyncClient(transport=transport, base_url="http://testserver",
                                      cookies=dict(stranger.cookies)) as b):
            sends = [a.post(url, json=body) for body in bodies + bodies[::4]]
            return await asyncio.gather(*sends, b.post(url, json={**bodies[0],
                                                                  "uuid": str(uuid.uuid4())}))

    *answers, foreign = asyncio.run(main())
    app.state.writer.close()
    assert [r.status_code for r in answers] == [200] * 50 and foreign.status_code == 404
    created = [r.json()["created"] for r in answers]
    assert sorted(created) == [False] * 10 + [True] * 40  # one of each pair made the row
    assert {r.json()["goal"] for r in answers} == {1}
    with session_factory(settings.database_url)() as s:
        stored = s.scalars(select(Stroke.uuid)).all()
    assert sorted(stored) == sorted(b["uuid"] for b in bodies)


def test_a_batch_that_loses_a_deadlock_runs_again(settings, study_id):
    """On PostgreSQL, the first run of a job takes part in a real deadlock with another
    connection (each holds a row the other wants; the job's side, with the shorter
    deadlock_timeout, is the one aborted): the writer runs the batch again, and every job
    of it is stored once and answered with its result, not the error."""
    if not settings.database_url.startswith("postgresql"):
        pytest.skip("SQLite takes the database's write lock at BEGIN: it cannot deadlock")
    from sqlalchemy import text

    from app.db import get_engine

    with session_factory(settings.database_url)() as s:
        a, b = Decline(study_id=study_id), Decline(study_id=study_id)
        s.add_all([a, b])
        s.commit()
        rows = (a.id, b.id)
    other_has_b, job_has_a = threading.Event(), threading.Event()
    runs: list[int] = []

    def other() -> None:  # holds b, then waits for a
        with get_engine(settings.database_url).connect() as conn:
            conn.execute(text("SET deadlock_timeout = '10s'"))
            conn.execute(text("SELECT id FROM declines WHERE id = :b FOR UPDATE"), {"b": rows[1]})
            other_has_b.set()
            job_has_a.wait(10)
            conn.execute(text("SELECT id FROM declines WHERE id = :a FOR UPDATE"), {"a": rows[0]})
            conn.commit()

    def deadlocking(session):
        runs.append(len(runs))
        if len(runs) == 1:
            session.execute(text("SET LOCAL deadlock_timeout = '100ms'"))
            session.execute(text("SELECT id FROM declines WHERE id = :a FOR UPDATE"),
                            {"a": rows[0]})
            job_has_a.set()
            assert other_has_b.wait(10)
            session.execute(text("SELECT id FROM declines WHERE id = :b FOR UPDATE"),
                            {"b": rows[1]})
        return "ok"

    thread = threading.Thread(target=other)
    thread.start()
    writer = BatchWriter(session_factory(settings.database_url))
    results = asyncio.run(queued_behind_a_gate(
        writer, [decline_job(study_id), deadlocking, decline_job(study_id)]))
    writer.close()
    thread.join(20)
    assert results[1:] == ["ok", "ok", "ok"] and len(runs) == 2
    assert declines(settings.database_url) == 2 + 2  # the two rows above, the batch's two
