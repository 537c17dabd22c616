"""A burst from one client against a bystander's page (integrity issue, round two, item 1).

One uvicorn server (`--workers N`; SQLite, or a fresh PostgreSQL database with `--postgres`)
with the demo's clips. A bystander on 127.0.0.2 asks for the welcome page `--bystander`
times in a row, first alone (the baseline) and then while 127.0.0.1 sends `--pages`
simultaneous anonymous requests for it and `--videos` video requests far ahead of playback
(which the server holds). Prints one JSON line: the status codes each side got (a 500 is a
failure), the bystander's p50 / p99 in both phases and the ratio of the loaded p99 to the
baseline's. Target: no 500 for anyone, bystander p99 < 1 s.

    python benchmarks/burst.py [--pages 500] [--videos 200] [--workers 1]
                               [--postgres postgresql://postgres@127.0.0.1:5432/test]
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import concurrent.futures
import multiprocessing
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
from record import emit  # benchmarks/record.py
from server_load import bench_database, prepare

from app.serving import child_server

ATTACKER, BYSTANDER = "127.0.0.1", "127.0.0.2"


async def _bystander(base: str, n: int) -> tuple[list[float], list[int]]:
    times, codes = [], []
    async with httpx.AsyncClient(base_url=base, timeout=120, transport=httpx.AsyncHTTPTransport(
            local_address=BYSTANDER)) as c:
        for _ in range(n):
            start = time.perf_counter()
            codes.append((await c.get("/s/bench")).status_code)
            times.append(time.perf_counter() - start)
    return times, codes


async def _burst(base: str, video: str, ahead: int, cookies, args) -> dict:
    limits = httpx.Limits(max_connections=args.pages + args.videos, max_keepalive_connections=0)

    def client(**kw) -> httpx.AsyncClient:
        return httpx.AsyncClient(base_url=base, timeout=120, limits=limits, **kw,
                                 transport=httpx.AsyncHTTPTransport(local_address=ATTACKER,
                                                                    limits=limits))

    async with client() as pages, client(cookies=cookies) as viewer:
        async def page() -> int:
            return (await pages.get("/s/bench")).status_code

        async def held() -> int:
            return (await viewer.get(video, headers={"Range": f"bytes={ahead}-"})).status_code

        # The bystander runs in a process of its own: in this one it would wait for the
        # burst's own client work (hundreds of requests on one event loop), which a real
        # bystander on another machine never does.
        with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context(
                "spawn")) as pool:
            bystander = pool.submit(_bystander_process, base, args.bystander, 0.3)
            out = await asyncio.gather(*[page() for _ in range(args.pages)],
                                       *[held() for _ in range(args.videos)])
            by = bystander.result()
    return {"pages": collections.Counter(out[:args.pages]),
            "videos": collections.Counter(out[args.pages:]), "bystander": by}


def _bystander_process(base: str, n: int, delay: float) -> tuple[list[float], list[int]]:
    time.sleep(delay)  # once the burst is in
    return asyncio.run(_bystander(base, n))


def _ms(values: list[float], q: float) -> float:
    return round(1000 * float(np.quantile(values, q)), 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pages", type=int, default=500)
    parser.add_argument("--videos", type=int, default=200)
    parser.add_argument("--bystander", type=int, default=50, help="bystander requests per phase")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--postgres", help="admin URL of a PostgreSQL server (a fresh database "
                                           "is created and dropped)")
    parser.add_argument("--data", default="demo-data", help="where the demo clips are (rendered "
                                                            "once if missing)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp, bench_database(Path(tmp), args.postgres) as url:
        clips = prepare(url, Path(args.data))
        env = {"LEGIBLE_DATABASE_URL": url, "LEGIBLE_CLIPS_DIR": str(clips),
               "LEGIBLE_DATA_DIR": tmp, "LEGIBLE_SECRET_KEY": "bench"}
        with child_server(env, workers=args.workers) as base:
            with httpx.Client(base_url=base, follow_redirects=True, timeout=30) as c:
                c.post("/s/bench/consent", data={"decision": "agree", "PROLIFIC_PID": "V1"})
                c.post("/s/bench/demographics", data={
                    "age_band": "18-24", "gender": "female", "familiarity": "2",
                    "prior_studies": "no"})
                page = c.get("/s/bench/step").text
                video = page.split('"video": "', 1)[1].split('"', 1)[0]
                head = c.get(video, headers={"Range": "bytes=0-0"})
                size = int(head.headers["content-range"].rsplit("/", 1)[1])
                cookies = dict(c.cookies)
            alone, alone_codes = asyncio.run(_bystander(base, args.bystander))
            loaded = asyncio.run(_burst(base, video, size * 3 // 4, cookies, args))
    times, codes = loaded["bystander"]
    emit({
        "benchmark": "burst", "database": "postgresql" if args.postgres else "sqlite",
        "workers": args.workers, "pages": dict(loaded["pages"]),
        "videos": dict(loaded["videos"]),
        "bystander_codes": dict(collections.Counter(alone_codes + codes)),
        "bystander_alone_p50_ms": _ms(alone, 0.5), "bystander_alone_p99_ms": _ms(alone, 0.99),
        "bystander_p50_ms": _ms(times, 0.5), "bystander_p99_ms": _ms(times, 0.99),
        "ratio": round(float(np.quantile(times, 0.99) / np.quantile(alone, 0.99)), 2),
        "errors_500": loaded["pages"].get(500, 0) + loaded["videos"].get(500, 0)
        + (alone_codes + codes).count(500)})


if __name__ == "__main__":
    main()
