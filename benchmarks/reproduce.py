"""`legible reproduce` end to end, from an empty folder: every stage, rendering included.

Targets: the small run (`--per-category 3 --participants 3 --episodes 300`)
in <= 3 min; with `--full`, the defaults (270 study clips, 3 x 8000 motions, 45 bots) in
<= 60 min on this 2-core machine. The test suite's small run reuses the demo's clips, so
this is where the whole small run, rendering included, is timed. The target is absolute,
so there is no baseline to measure beside it: the JSON line gives each stage's seconds,
the total and its ratio to the target.

    python benchmarks/reproduce.py [--full] [--workers 2] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from click.testing import CliRunner
from record import FOLDER, emit  # benchmarks/record.py

from legible.cli import main as legible

SMALL = ["--per-category", "3", "--participants", "3", "--episodes", "300",
         "--power-simulations", "50"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="the defaults (the 60 min target)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=2027)
    parser.add_argument("--keep", type=Path, help="run in this folder and keep it")
    args = parser.parse_args()
    name = "reproduce_full" if args.full else "reproduce_small"
    load_before = round(os.getloadavg()[0], 2)  # what else ran at the start (emit: the end)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep or Path(tmp) / "run"
        options = ([] if args.full else SMALL) + ["--seed", str(args.seed), "--workers",
                                                 str(args.workers), "--quiet"]
        start = time.perf_counter()
        result = CliRunner().invoke(legible, ["reproduce", "--out", str(out), *options])
        total = time.perf_counter() - start
        if result.exit_code != 0:
            sys.exit(f"legible reproduce failed:\n{result.output}")
        stages = json.loads((out / "reproduce.json").read_text())["stage_seconds"]
        if args.full:  # the report beside the figures: the results page quotes its sections
            FOLDER.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(out / "report.md", FOLDER / f"{name}_report.md")
    target = 3600 if args.full else 180
    emit({"benchmark": "reproduce", "run": "full" if args.full else "small",
                      "workers": args.workers, "stage_seconds": stages,
                      "total_s": round(total, 1), "target_s": target,
                      "ratio_to_target": round(total / target, 3),
                      "load_average_1min_at_start": load_before},
         name=name)


if __name__ == "__main__":
    main()
