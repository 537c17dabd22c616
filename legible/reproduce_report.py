"""The last stage of `legible reproduce`: Fig. 6 and Fig. 7, and the report, written from
what the output folder holds (nothing is recomputed, so a rerun regenerates it byte for
byte)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from contracts import methods as registry
from contracts.exports import MEASURE_LABELS
from contracts.names import CATEGORIES

if TYPE_CHECKING:
    from legible.reproduce import Reproduction

#: Scenario seed of the Section V evaluation (`legible evaluate`'s default): the clip set
#: has its own seed, which stays secret in a real study.
EVALUATION_SEED = 0
#: Fig. 6 draws the first scenario of each category (evaluation seed) on which all three
#: methods succeed, looking this far.
FIG6_TRIES = 10
#: The stages in the order they run (the report lists their times so).
STAGES = ("policies", "evaluate", "clips", "study", "bots", "analysis")


def analysed(export: Path):
    """The analysis of one exported study, read back as `legible analyze` reads it."""
    from study.analysis import tidy
    from study.analysis.report import analyse

    likert = tidy.read_likert(export / "likert.csv")
    return analyse(tidy.read_responses(export / "responses.csv"),
                   likert if len(likert) else None)


def draw_figures(run: Reproduction) -> None:
    """Fig. 6 (every method on one evaluation scenario per category) and Fig. 7
    (each policy's training curves, as `legible train` drew them)."""
    from training.config import EnvConfig
    from training.plots import fig6
    from training.run_dir import FIGURE_FILE
    from training.scenarios import scenario

    folder = run.out / "figures"
    folder.mkdir(exist_ok=True)
    for category in CATEGORIES:
        path = folder / f"fig6_{category}.png"
        if not path.exists():
            fig6(run.sources(), (scenario(EVALUATION_SEED, category, index, EnvConfig())
                                  for index in range(FIG6_TRIES)), path)
    for method in run.config.methods:
        curves = run.runs / method / FIGURE_FILE
        if curves.exists():
            shutil.copyfile(curves, folder / f"fig7_{method}.png")


def write_report(run: Reproduction) -> dict[str, Path]:
    """The report from what is on disk (nothing is recomputed)."""
    from study.reproduction import Run, write

    analyses, power = {}, {}
    for observer in run.observers:
        folder = run.out / "analysis" / observer
        analyses[observer] = analysed(folder / "export")
        power[observer] = pd.read_csv(folder / "power.csv")
    evaluations = {m: json.loads((run.out / "evaluation" / f"{m}.json").read_text())
                   for m in run.config.methods}
    stage = run.state.get("stage_seconds", {})
    facts = {"policies": run.policies_fact(),
             "clip seed": run.state["seed"], "per category": run.config.per_category,
             "clips per category per block": run.config.clips_per_category,
             "bots per observer": run.config.participants,
             "observers": ", ".join(run.observers),
             "evaluation episodes per method": run.config.episodes,
             **{f"stage {k} (s)": stage[k] for k in STAGES if k in stage}}
    figures = {
        "Fig. 6: one scenario per category": [
            (f"figures/fig6_{c}.png", f"Fig. 6, {c.replace('_', ' ')}: each method's path "
                                      "on one evaluation scenario") for c in CATEGORIES],
        "Fig. 7: training curves": [
            (f"figures/fig7_{m}.png", f"Fig. 7, {registry.display_name(m)}: training curves")
            for m in run.config.methods
            if (run.out / "figures" / f"fig7_{m}.png").exists()],
        "Box plots": [
            (f"analysis/{o}/box_{m}.png", f"{o} bots: {MEASURE_LABELS[m]} per method")
            for o in run.observers
            for m in ("trajectory_ratio", "time_ratio", "legibility")
            if (run.out / "analysis" / o / f"box_{m}.png").exists()]}
    from study.analysis.manifest import load_clips
    from study.reproduction import motion_rows

    motions = motion_rows(load_clips(run.clips / "study").values())
    return write(Run(facts, evaluations, analyses, power, figures, motions), run.out)
