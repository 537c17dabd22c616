"""Analysis speed: 1 M strokes over 20 k responses, from strokes.csv to Tables II–III.

Target: ≤ 10 s on this machine. The baseline measured in the same run is the I/O
floor, reading strokes.csv with pandas; the JSON line gives each stage and the ratios of the
total to that floor and to the target.

    python benchmarks/analysis.py [--responses 20000] [--strokes-per-response 50]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from record import emit  # benchmarks/record.py

from contracts.manifest import Manifest
from study.analysis.manifest import load_clips
from study.analysis.report import analyse, write_report
from study.analysis.tidy import read_strokes, responses_from_strokes
from study.synthetic import make_clips


def make_strokes(manifest: Manifest, responses: int, per: int,
                 seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    rng = np.random.default_rng(seed)
    clips = manifest.clips
    pick = rng.integers(len(clips), size=responses)
    clip_ids = np.array([c.id for c in clips])[pick]
    true = np.array([c.true_goal for c in clips])[pick]
    dur = np.array([c.duration_s for c in clips])[pick]
    participant = np.array([f"P{i:05d}" for i in range(responses // 45 + 1)])[np.arange(responses) // 45]
    views = pd.DataFrame({"participant": participant, "clip": clip_ids, "view": np.arange(responses) + 1,
                          "block": 1, "view_status": "completed"})
    ends = np.sort(rng.uniform(0, 1.1, size=(responses, per)), axis=1) * dur[:, None]
    goals = rng.integers(3, size=(responses, per))
    goals[:, -per // 5:] = true[:, None]  # the last fifth settles on the true goal
    strokes = pd.DataFrame({
        "participant": np.repeat(participant, per), "clip": np.repeat(clip_ids, per),
        "view": np.repeat(views["view"].to_numpy(), per), "stroke": np.tile(np.arange(1, per + 1), responses),
        "start_s": (ends - 0.2).ravel(), "end_s": ends.ravel(), "goal": goals.ravel(), "n_points": 20})
    return strokes, views


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--responses", type=int, default=20_000)
    parser.add_argument("--strokes-per-response", type=int, default=50)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        manifest = make_clips(per_method=90, fps=30)
        (tmp / "clips").mkdir()
        manifest.write(tmp / "clips")
        strokes, views = make_strokes(manifest, args.responses, args.strokes_per_response)
        strokes.to_csv(tmp / "strokes.csv", index=False)

        t0 = time.perf_counter()
        baseline = pd.read_csv(tmp / "strokes.csv")
        t_floor = time.perf_counter() - t0

        t0 = time.perf_counter()
        table = read_strokes(tmp / "strokes.csv")
        clips = load_clips(tmp / "clips")
        t_read = time.perf_counter() - t0
        t0 = time.perf_counter()
        responses = responses_from_strokes(table, clips, views)
        t_measures = time.perf_counter() - t0
        t0 = time.perf_counter()
        result = analyse(responses)
        t_tables = time.perf_counter() - t0
        t0 = time.perf_counter()
        write_report(result, tmp / "out")
        t_report = time.perf_counter() - t0
    total = t_read + t_measures + t_tables
    emit({
        "benchmark": "analysis", "strokes": len(baseline), "responses": len(responses),
        "read_s": round(t_read, 3), "measures_s": round(t_measures, 3),
        "tables_s": round(t_tables, 3), "total_s": round(total, 3),
        "report_and_plots_s": round(t_report, 3), "baseline_csv_read_s": round(t_floor, 3),
        "ratio_total_to_csv_read": round(total / t_floor, 2), "target_s": 10.0,
        "ratio_total_to_target": round(total / 10.0, 3),
    })


if __name__ == "__main__":
    main()
