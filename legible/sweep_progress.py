"""Where a sweep stands, read from its trials' folders (so any process can show it), and
the driver's own clock and its live table of the trials."""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from legible.sweep import SweepSpec

TIME_FILE = "driver-time.json"


def trial_name(method: str, seed: int) -> str:
    """A trial's run folder under runs/."""
    return f"{method}-s{seed}"


def write_json(path: Path, data: Any) -> None:
    """Written whole or not at all (a temporary file, then a rename): a reader never sees
    half a file, whatever kills the writer."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


@dataclass
class TrialStatus:
    name: str
    stage: str
    iteration: int
    iterations: int
    updates: int
    total_updates: int


def trial_status(folder: Path, spec: SweepSpec, method: str, seed: int) -> TrialStatus:
    """Where a trial stands, from its files alone (so any process can show it)."""
    from training.run_dir import CONFIG_FILE, METRICS_FILE, checkpoints
    from training.train_config import train_config

    run = folder / "runs" / trial_name(method, seed)
    config = train_config(spec.options(method, seed))
    total = config.iterations * config.updates_per_iteration
    iteration = max((c.iteration for c in checkpoints(run)), default=0)
    updates = 0
    metrics = run / METRICS_FILE
    if metrics.exists():
        with open(metrics, newline="") as f:
            updates = sum(1 for r in csv.DictReader(f) if r.get("kind") == "ppo")
    if (run / "trial.json").exists():
        stage = "done"
    elif (run / "sweep-evaluation.json").exists():
        stage = "measuring"
    elif iteration >= config.iterations:
        stage = "evaluating"
    elif (run / CONFIG_FILE).exists():
        stage = "training"
    else:
        stage = "pending"
    return TrialStatus(trial_name(method, seed), stage, iteration, config.iterations,
                       min(updates, total), total)


def status_rows(statuses: list[TrialStatus], errors: dict[str, str]) -> list[str]:
    """One line per trial: name, status, iteration and PPO updates done."""
    rows = []
    for s in statuses:
        stage = "failed" if s.name in errors else s.stage
        rows.append(f"{s.name:<16}{stage:<12}{f'{s.iteration}/{s.iterations}':>10}"
                    f"{f'{s.updates}/{s.total_updates}':>14}")
    return rows


STATUS_HEADER = f"{'trial':<16}{'status':<12}{'iteration':>10}{'updates':>14}"


class DriverClock:
    """The sweep's wall time over every run of its driver: what "the sweep took" means for
    one that resumed (trials' own times overlap on a shared machine and leave out the
    waits). Each run with work adds a segment and rewrites it at every poll, so a driver
    killed without warning (a session's end) loses at most a poll's time; the training a
    killed trial had not checkpointed is redone, and counted again, after the resume."""

    def __init__(self, folder: Path, cpus: float):
        self.path = folder / TIME_FILE
        self.segments: list[dict] = (json.loads(self.path.read_text())["segments"]
                                     if self.path.exists() else [])
        self.started = time.time()
        self.segments.append({"started": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                       time.gmtime(self.started)),
                              "cpus": cpus, "wall_s": 0.0})
        self.tick(0)

    def tick(self, trials_done: int) -> None:
        self.segments[-1] |= {"wall_s": round(time.time() - self.started, 1),
                              "trials_done": trials_done}
        write_json(self.path, {"wall_s": round(sum(s["wall_s"] for s in self.segments), 1),
                                "segments": self.segments})


def driver_time(folder: Path) -> dict | None:
    """driver-time.json's content, or None for a sweep run before the driver recorded it."""
    path = folder / TIME_FILE
    return json.loads(path.read_text()) if path.exists() else None


class LiveTable:
    """The trials' table: redrawn in place on a terminal; elsewhere (a log file) the
    header once and then only the rows that changed."""

    def __init__(self, echo: Callable[[str], None], tty: bool):
        self.echo, self.tty = echo, tty
        self.shown: list[str] = []

    def show(self, rows: list[str]) -> None:
        if rows == self.shown:
            return
        if self.tty:
            up = f"\x1b[{len(self.shown) + 1}F" if self.shown else ""
            self.echo(up + "\n".join([STATUS_HEADER, *rows]) + "\x1b[J")
        else:
            if not self.shown:
                self.echo(STATUS_HEADER)
            changed = [r for i, r in enumerate(rows) if i >= len(self.shown) or self.shown[i] != r]
            for row in changed:
                self.echo(row)
        self.shown = rows
