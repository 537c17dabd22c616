"""`legible calibrate` measured: how often its intervals hold the parameters a
simulated study was played with and how wide they are, and how close the observer fitted to
the paper's Table II brings bots to the paper, against the default bots in the same run.

Recovery: `--studies` simulated studies of 15 people (a session each: 15 clips per method)
of known parameters on the bundled policies' study test sets (`--set-seed`, no choice made
on it); per parameter the share of studies whose interval holds the true value and the
widest and median half-width as a share of the value. The lapse rate's width at smaller
rates (a binomial share) is measured too. The same for the seq2seq observer (the bundled
TrajDist predictor, β held at its scale, the threshold fitted) with the same person.

The paper: the fit on the bundled 30-per-category tracks of set seed 0 (as shipped in
study/observers/paper.json), its bots (200 simulated people) on the held-out set seed 4242,
each method's mean trajectory and time ratio against the paper's; the baseline is the
default Bayes bots (β 10, threshold 0.6, delay 0.6 s, no noise) on the same clips. The
same for the seq2seq observer fitted to the paper, against the default seq2seq bots.

    python benchmarks/calibration.py [--studies 40] [--set-seed 4242]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
from record import emit  # benchmarks/record.py

from legible.policies import BUNDLED, policy_sources
from study.analysis import tidy
from study.analysis.calibration import calibrate
from study.analysis.manifest import load_clips
from study.analysis.observers import observe, observe_people
from study.analysis.paper_fit import fit_paper
from study.config import (
    BotConfig,
    CalibratedObserver,
    CalibrationConfig,
    ObserverConfig,
    PersonNoise,
)
from study.paper import paper_results
from training.clips import build_track_set

TRUTH = CalibratedObserver(6.0, 0.7, 0.45, PersonNoise(noise=0.12, delay_sd_s=0.15))
#: The seq2seq observer (the bundled TrajDist run's predictor) with the same person; its β
#: is held at the observer's scale, the threshold fitted.
SEQ2SEQ_TRUTH = CalibratedObserver(ObserverConfig().seq2seq_beta, 0.7, 0.45, TRUTH.person,
                                   observer="seq2seq", predictor=str(BUNDLED / "trajdist"))
FITTED = ("beta", "threshold", "reaction_delay_s", "delay_sd_s", "noise")
METHODS = ("fastapp", "effdist", "trajdist")


def tracks_of(root: Path, seed: int, per_category: int) -> dict:
    for source in policy_sources(BUNDLED):
        build_track_set([source], root / f"{seed}" / source.method / "manifest.json",
                        per_category, seed)
    return load_clips(root / f"{seed}")


def recovery(tracks: dict, truth: CalibratedObserver, studies: int, bootstrap: int) -> dict:
    values = truth.parameters()
    fitted = tuple(p for p in FITTED if not (p == "beta" and truth.observer == "seq2seq"))
    held = {p: 0 for p in fitted}
    widths: dict[str, list[float]] = {p: [] for p in fitted}
    seconds = []
    for k in range(studies):
        strokes, _ = observe_people(tracks.values(), truth, participants=15, seed=1000 + k)
        began = time.perf_counter()
        model = calibrate(strokes, tracks, CalibrationConfig(bootstrap=bootstrap),
                          observer=truth.observer, predictor=truth.predictor).model
        seconds.append(time.perf_counter() - began)
        for p in fitted:
            lo, hi = model.intervals[p]
            held[p] += lo <= values[p] <= hi
            widths[p].append((hi - lo) / 2 / values[p])
    return {"studies": studies, "held": {p: round(held[p] / studies, 3) for p in fitted},
            "half_width_max": {p: round(max(widths[p]), 3) for p in fitted},
            "half_width_median": {p: round(float(np.median(widths[p])), 3) for p in fitted},
            "fit_s_median": round(float(np.median(seconds)), 2)}


def means(tracks: dict, strokes, views) -> dict:
    """Per method: each ratio's mean and SD over effective views, and the accuracy."""
    table = tidy.responses_from_strokes(strokes, tracks, views)
    out = {}
    for m in METHODS:
        mine = table[table.method == m]
        eff = mine[mine.effective.astype(bool)]
        out[m] = {"trajectory_ratio": round(float(eff.trajectory_ratio.mean()), 3),
                  "time_ratio": round(float(eff.time_ratio.mean()), 3),
                  "trajectory_ratio_sd": round(float(eff.trajectory_ratio.std()), 3),
                  "time_ratio_sd": round(float(eff.time_ratio.std()), 3),
                  "accuracy": round(len(eff) / len(mine), 3)}
    return out


def off_paper(ours: dict) -> dict:
    """The largest distance from the paper over the methods: of each ratio's mean and SD,
    and of the accuracy (effective responses of those shown)."""
    paper = paper_results()
    shown = paper.participants * 15
    out = {}
    for meas in ("trajectory_ratio", "time_ratio"):
        out[meas] = round(max(abs(ours[m][meas] - paper.table2[meas][m][0]) for m in METHODS), 3)
        out[f"{meas}_sd"] = round(max(abs(ours[m][f"{meas}_sd"] - paper.table2[meas][m][1])
                                      for m in METHODS), 3)
    out["accuracy"] = round(max(abs(ours[m]["accuracy"] - paper.effective_responses[m] / shown)
                                for m in METHODS), 3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--studies", type=int, default=40)
    parser.add_argument("--bootstrap", type=int, default=200)
    parser.add_argument("--set-seed", type=int, default=4242)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        study_set = tracks_of(root, args.set_seed, 10)
        result = {"benchmark": "calibration", "set_seed": args.set_seed,
                  "truth": TRUTH.parameters(),
                  "recovery": recovery(study_set, TRUTH, args.studies, args.bootstrap),
                  "seq2seq_truth": SEQ2SEQ_TRUTH.parameters(),
                  "seq2seq_recovery": recovery(study_set, SEQ2SEQ_TRUTH, args.studies,
                                               args.bootstrap)}
        for rate in (0.05, 0.1):
            low = dataclasses.replace(TRUTH, person=dataclasses.replace(TRUTH.person, noise=rate))
            result[f"noise_{rate}_half_width_median"] = recovery(
                study_set, low, 10, args.bootstrap)["half_width_median"]["noise"]
        fit = fit_paper(tracks_of(root, 0, 30))
        held_out = tracks_of(root, 4242, 30)
        bots = means(held_out, *observe_people(held_out.values(), fit.model, participants=200,
                                               seed=1))
        default = BotConfig().observer_config
        baseline = means(held_out, *observe(held_out.values(), "bayes", default))
        result["paper"] = {"fitted": fit.model.parameters(), "chi2": round(fit.chi2, 1),
                           "bots_held_out": bots, "default_bots_held_out": baseline,
                           "off_paper": off_paper(bots), "default_off_paper": off_paper(baseline),
                           "reachable_trajectory_ratio": {m: round(v, 3) for m, v in
                                                          fit.reachable.items()}}
        fit = fit_paper(tracks_of(root, 0, 30), observer="seq2seq",
                        predictor=SEQ2SEQ_TRUTH.predictor)
        bots = means(held_out, *observe_people(held_out.values(), fit.model, participants=200,
                                               seed=1))
        default = dataclasses.replace(default, predictor=SEQ2SEQ_TRUTH.predictor)
        baseline = means(held_out, *observe(held_out.values(), "seq2seq", default))
        result["seq2seq_paper"] = {"fitted": fit.model.parameters(), "chi2": round(fit.chi2, 1),
                                   "bots_held_out": bots, "default_bots_held_out": baseline,
                                   "off_paper": off_paper(bots),
                                   "default_off_paper": off_paper(baseline)}
        result["time_ratio_off_ratio"] = round(result["paper"]["off_paper"]["time_ratio"]
                                               / result["paper"]["default_off_paper"]["time_ratio"], 2)
    emit(result)


if __name__ == "__main__":
    main()
