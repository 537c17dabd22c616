"""Stroke ingestion under load: N simulated participants (async HTTP clients on this machine)
against one uvicorn worker on SQLite (or `--workers N`, or a fresh PostgreSQL database with
`--postgres`), compared with the same server's trivial endpoint in the same run. Counts lost
and duplicate events (both must be 0).

Phases: enrol N participants; the realistic schedule (a request every ~1.5 s per
participant, jittered) against the trivial endpoint `/api/health`, the latency baseline;
the same schedule sending strokes (the realistic phase); a full-speed phase (every
participant sends back to back, 5 % of them re-sent as a retry would); the trivial endpoint
at full speed with the same concurrency. Targets: stroke p99 < 50 ms at 200
participants on SQLite; full-speed ingestion >= 30 % of the trivial endpoint's requests per
second.

    python benchmarks/server_load.py [--participants 200] [--seconds 10] [--workers 1]
                                     [--postgres postgresql://postgres@127.0.0.1:5432/test]
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import os
import random
import re
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import numpy as np
from record import emit  # benchmarks/record.py
from sqlalchemy.engine import make_url

os.environ.setdefault("MUJOCO_GL", "egl")  # the demo clips are rendered off-screen

from app.db import normalise_url, session_factory, upgrade  # noqa: E402
from app.services.studies import create_study  # noqa: E402
from app.serving import child_server  # noqa: E402
from study.protocol import StudyConfig  # noqa: E402


@contextmanager
def bench_database(tmp: Path, postgres: str | None) -> Iterator[str]:
    """A fresh database: SQLite in `tmp`, or a new database on the PostgreSQL server that the
    admin URL `postgres` reaches, dropped afterwards."""
    if postgres is None:
        yield f"sqlite:///{tmp / 'bench.db'}"
        return
    import psycopg

    name = f"legible_bench_{uuid.uuid4().hex[:8]}"
    with psycopg.connect(postgres, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    try:
        yield normalise_url(postgres).rsplit("/", 1)[0] + "/" + name
    finally:
        with psycopg.connect(postgres, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def prepare(bench_url: str, data: Path) -> Path:
    from legible.demo import demo_sources, prepare_demo

    prepare_demo(data)  # the demo clips, rendered once and then reused
    upgrade(bench_url)
    with session_factory(bench_url)() as s:
        create_study(s, StudyConfig.model_validate({
            "name": "bench", "clip_sets": ["demo"], "practice_set": "practice",
            "methods": [s.method for s in demo_sources()], "clips_per_category": 1}),
            data / "clips")
        s.commit()
    return data / "clips"


def stroke_body() -> dict:
    t0 = random.uniform(0.2, 3.0)
    pts = [[50 + 10 * np.cos(a), 60 + 10 * np.sin(a), t0 + 0.02 * k, 1.7e12 + 16 * k]
           for k, a in enumerate(np.linspace(0, 2 * np.pi, 24))]
    return {"uuid": str(uuid.uuid4()), "points": pts, "display": [640, 480], "client_goal": 0}


async def enrol(base: str, k: int) -> tuple[httpx.AsyncClient, str]:
    c = httpx.AsyncClient(base_url=base, follow_redirects=True, timeout=60,
                          limits=httpx.Limits(max_connections=1))
    await c.post("/s/bench/consent", data={"decision": "agree", "PROLIFIC_PID": f"B{k}"})
    await c.post("/s/bench/demographics", data={"age_band": "18-24", "gender": "female",
                                               "familiarity": "2", "prior_studies": "no"})
    page = (await c.get("/s/bench/step")).text
    return c, re.search(r'"key": "([^"]+)"', page).group(1)


async def run_load(args, tmp: Path, db_url: str) -> dict:
    clips = prepare(db_url, Path(args.data))
    env = {"LEGIBLE_DATABASE_URL": db_url, "LEGIBLE_CLIPS_DIR": str(clips),
           "LEGIBLE_DATA_DIR": str(tmp), "LEGIBLE_SECRET_KEY": "bench",
           # every simulated participant comes from this machine's address
           "LEGIBLE_ENROL_MAX_PER_CLIENT": "0", "LEGIBLE_CLIENT_MAX_REQUESTS": "10000",
           "LEGIBLE_CLIENT_MAX_QUEUED": "10000"}
    with child_server(env, workers=args.workers) as base:
        sem = asyncio.Semaphore(20)

        async def guarded(k):
            async with sem:
                return await enrol(base, k)

        clients = await asyncio.gather(*(guarded(k) for k in range(args.participants)))
        # The clients are the instrument: their own full garbage collections (numpy, httpx,
        # 200 clients) would stall every request in flight and be counted as server latency.
        gc.collect()
        gc.freeze()
        acked: set[str] = set()
        sent = 0
        errors: dict[str, int] = {}
        lat_real, lat_full, lat_trivial, lat_trivial_real = [], [], [], []

        async def post(c, key, body, record):
            nonlocal sent
            start = time.perf_counter()
            try:
                status = (await c.post(f"/api/views/{key}/strokes", json=body)).status_code
            except httpx.HTTPError as exc:
                status = type(exc).__name__
            record.append(time.perf_counter() - start)
            sent += 1
            if status == 200:
                acked.add(body["uuid"])
            else:  # not acknowledged: a real client keeps it queued and retries
                errors[str(status)] = errors.get(str(status), 0) + 1
            return status

        async def realistic(c, key, until):
            await asyncio.sleep(random.uniform(0, 1.5))
            while time.perf_counter() < until:
                await post(c, key, stroke_body(), lat_real)
                await asyncio.sleep(random.uniform(1.0, 2.0))

        async def realistic_trivial(c, until):
            """The realistic schedule against /api/health: the latency that the clients and
            the shared CPU add by themselves, the baseline of the stroke p99."""
            await asyncio.sleep(random.uniform(0, 1.5))
            while time.perf_counter() < until:
                start = time.perf_counter()
                await c.get("/api/health")
                lat_trivial_real.append(time.perf_counter() - start)
                await asyncio.sleep(random.uniform(1.0, 2.0))

        async def full_speed(c, key, until):
            while time.perf_counter() < until:
                body = stroke_body()
                await post(c, key, body, lat_full)
                if random.random() < 0.05:  # a retry of an acknowledged event
                    await post(c, key, body, lat_full)

        async def trivial(c, until):
            while time.perf_counter() < until:
                start = time.perf_counter()
                await c.get("/api/health")
                lat_trivial.append(time.perf_counter() - start)

        t = time.perf_counter()
        await asyncio.gather(*(realistic_trivial(c, t + args.seconds) for c, _ in clients))
        t = time.perf_counter()
        await asyncio.gather(*(realistic(c, k, t + args.seconds) for c, k in clients))
        t = time.perf_counter()
        await asyncio.gather(*(full_speed(c, k, t + 5) for c, k in clients))
        full_wall = time.perf_counter() - t
        t = time.perf_counter()
        await asyncio.gather(*(trivial(c, t + 5) for c, _ in clients))
        trivial_wall = time.perf_counter() - t
        for c, _ in clients:
            await c.aclose()
    from sqlalchemy import func, select

    from app.models import Stroke

    with session_factory(db_url)() as s:
        stored = set(s.scalars(select(Stroke.uuid)))
        rows = s.scalar(select(func.count(Stroke.id)))
    ms = lambda xs, q: round(1000 * float(np.percentile(xs, q)), 2)  # noqa: E731
    full_rps, trivial_rps = len(lat_full) / full_wall, len(lat_trivial) / trivial_wall
    return {
        "benchmark": "server_load", "participants": args.participants,
        "database": make_url(db_url).get_backend_name(), "workers": args.workers,
        "realistic_strokes": len(lat_real), "stroke_p50_ms": ms(lat_real, 50),
        "stroke_p99_ms": ms(lat_real, 99), "trivial_realistic_p50_ms": ms(lat_trivial_real, 50),
        "trivial_realistic_p99_ms": ms(lat_trivial_real, 99),
        "ratio_stroke_p99_to_trivial_realistic": round(
            float(np.percentile(lat_real, 99) / np.percentile(lat_trivial_real, 99)), 2),
        "full_speed_strokes_per_s": round(full_rps, 1),
        "full_speed_p50_ms": ms(lat_full, 50), "full_speed_p99_ms": ms(lat_full, 99),
        "trivial_requests_per_s": round(trivial_rps, 1), "trivial_p50_ms": ms(lat_trivial, 50),
        "trivial_p99_ms": ms(lat_trivial, 99),
        "ratio_ingestion_to_trivial": round(full_rps / trivial_rps, 3),
        "lost_events": len(acked - stored), "duplicate_events": rows - len(stored),
        "unacknowledged_by_status": errors,
        "targets": {"stroke_p99_ms": 50, "ratio_ingestion_to_trivial": 0.3},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--data", default="demo-data", help="The demo's data folder (clips).")
    parser.add_argument("--workers", type=int, default=1, help="uvicorn worker processes")
    parser.add_argument("--postgres", metavar="ADMIN_URL", default=None,
                        help="run on a fresh database on this PostgreSQL server (created and "
                             "dropped), e.g. postgresql://postgres@127.0.0.1:5432/test; "
                             "default: SQLite")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="legible-bench-"))
    with bench_database(tmp, args.postgres) as db_url:
        result = asyncio.run(run_load(args, tmp, db_url))
    emit(result, name=f"server_load_{result['database']}_w{args.workers}")


if __name__ == "__main__":
    main()
