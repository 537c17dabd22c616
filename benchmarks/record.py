"""Where a benchmark's figures go: its JSON line on standard output, and the same object
in `results/benchmarks/NAME.json` (committed), which the docs pages' figures of that
benchmark are read from (tools/docs_figures.py). A run overwrites its file: the file is the
latest measurement, with the machine it ran on."""

from __future__ import annotations

import datetime as dt
import json
import os
import platform
from pathlib import Path

FOLDER = Path(__file__).resolve().parent.parent / "results" / "benchmarks"


def emit(result: dict, name: str | None = None) -> None:
    """Print `result` as one JSON line and keep it as results/benchmarks/NAME.json, NAME
    its "benchmark" entry unless `name` is given (one benchmark run several ways, e.g. on
    SQLite and on PostgreSQL, keeps a file per way)."""
    print(json.dumps(result), flush=True)
    FOLDER.mkdir(parents=True, exist_ok=True)
    record = {**result, "measured": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
              "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                          # what else ran: a figure measured beside other work says so
                          "load_average_1min": round(os.getloadavg()[0], 2)}}
    (FOLDER / f"{name or result['benchmark']}.json").write_text(json.dumps(record, indent=1) + "\n")
