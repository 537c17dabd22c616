"""The report of a sweep folder (legible/sweep.py): per seed, across seeds, and the targets.

Everything is read from the trials' files, so the report can be rewritten at any time, for
a finished sweep or one still running (trials not done are left out and counted).

Per trial: success, collisions and timeouts on the random scenarios of every evaluation seed
(pooled), path / start–goal ratio and, on the study test set, the Bayes observer's
trajectory and time ratio and Dragan's motion legibility, each against the pooled FastApp
seeds (one-sided rank-sum p that the trajectory ratio is higher). Across seeds: mean and
IQM of each legible method's per-seed difference from FastApp with 95 % stratified
bootstrap intervals, the probability of improvement, a performance profile and Fig. 7 with
a band across seeds (study/analysis/across_seeds.py).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from contracts import methods as registry
from legible.sweep import BASELINE, SPEC_FILE, SweepSpec
from legible.sweep_progress import TIME_FILE, driver_time, trial_name
from study.analysis.across_seeds import (
    difference_interval,
    performance_profile,
    probability_of_improvement,
)
from study.analysis.report import markdown_table
from training.run_dir import METRICS_FILE

CONTROL = registry.CONTROL


@dataclass(frozen=True)
class Targets:
    """The bar a recipe must clear (the project's targets): per legible seed against the pooled
    FastApp seeds, and for every FastApp seed against the scripted reach."""

    trajectory_gain: float = 0.10
    p_max: float = 0.01
    path_x: float = 1.2
    success_min: float = 0.95
    collision_max: float = 0.02
    fastapp_to_scripted: float = 0.05
    seeds_needed: int = 4
    iqm_low_min: float = 0.08


def _one_sided_p(a: pd.Series, b: pd.Series) -> float:
    """One-sided Wilcoxon rank-sum p that `a` is stochastically larger (normal
    approximation with tie and continuity corrections; NaN, a wrong final guess, dropped)."""
    a, b = a.dropna(), b.dropna()
    if len(a) == 0 or len(b) == 0:
        return math.nan
    return float(stats.mannwhitneyu(a, b, alternative="greater", method="asymptotic").pvalue)


def load_trials(folder: Path) -> tuple[SweepSpec, pd.DataFrame, pd.DataFrame, int]:
    """(spec, one row per done trial, every clip's measures, trials not done yet)."""
    spec = SweepSpec.from_json(json.loads((folder / SPEC_FILE).read_text()))
    rows, clips, missing = [], [], 0
    for method, seed in spec.trials():
        run = folder / "runs" / trial_name(method, seed)
        if not (run / "trial.json").exists():
            missing += 1
            continue
        trial = json.loads((run / "trial.json").read_text())
        ev = json.loads((run / "sweep-evaluation.json").read_text())
        leg = pd.read_csv(run / "legibility.csv").assign(trial=run.name, seed=seed)
        clips.append(leg)
        rows.append({"trial": run.name, "method": method, "seed": seed,
                     "env_steps": trial["env_steps"], "train_min": trial["train_wall_s"] / 60,
                     "train_time_partial": bool(trial.get("train_time_partial", False)),
                     **{k: ev["pooled"][k] for k in ("episodes", "success_rate",
                                                      "collision_rate", "timeout_rate")},
                     "collision_by_seed": " / ".join(
                         f"{v['collision_rate']:.3f}" for v in ev["per_seed"].values()),
                     "path_ratio": leg.path_ratio.mean(),
                     "trajectory_ratio": leg.trajectory_ratio.mean(),
                     "time_ratio": leg.time_ratio.mean(),
                     "motion_legibility": leg.motion_legibility.mean(),
                     "clips": len(leg)})
    base = folder / "baseline" / "legibility.csv"
    if base.exists():
        clips.append(pd.read_csv(base).assign(trial=BASELINE, seed=-1))
    return spec, pd.DataFrame(rows), (pd.concat(clips, ignore_index=True) if clips
                                      else pd.DataFrame()), missing


def per_seed_table(trials: pd.DataFrame, clips: pd.DataFrame,
                   targets: Targets = Targets()) -> pd.DataFrame:
    """Each trial against the pooled FastApp seeds (FastApp trials against the scripted
    reach) with whether it meets the targets."""
    out = trials.copy()
    control = clips[clips.method == CONTROL]
    scripted = clips[clips.method == BASELINE]
    control_path = control.path_ratio.mean()
    rows = []
    for _, t in out.iterrows():
        mine = clips[clips.trial == t.trial]
        row: dict[str, object] = {}
        safe = t.success_rate >= targets.success_min and t.collision_rate <= targets.collision_max
        if t.method == CONTROL:
            gap = t.trajectory_ratio - scripted.trajectory_ratio.mean()
            row.update(vs="scripted", trajectory_diff=gap, p=math.nan, path_x=math.nan,
                       legibility_diff=t.motion_legibility - scripted.motion_legibility.mean(),
                       meets=bool(safe and abs(gap) <= targets.fastapp_to_scripted))
        else:
            diff = t.trajectory_ratio - control.trajectory_ratio.mean()
            p = _one_sided_p(mine.trajectory_ratio, control.trajectory_ratio)
            path_x = t.path_ratio / control_path
            row.update(vs=CONTROL, trajectory_diff=diff, p=p, path_x=path_x,
                       legibility_diff=t.motion_legibility - control.motion_legibility.mean(),
                       meets=bool(safe and diff >= targets.trajectory_gain
                                  and p < targets.p_max and path_x >= targets.path_x))
        rows.append(row)
    return pd.concat([out.reset_index(drop=True), pd.DataFrame(rows)], axis=1)


def across_seeds(table: pd.DataFrame, measure: str = "trajectory_ratio",
                 seed: int = 0) -> pd.DataFrame:
    """Per legible method: mean and IQM of its seeds' difference from FastApp (per-seed
    means) with 95 % stratified bootstrap intervals, and the probability of improvement."""
    control = table[table.method == CONTROL][measure].to_numpy(float)
    rows = []
    for method in [m for m in table.method.unique() if m != CONTROL]:
        mine = table[table.method == method][measure].to_numpy(float)
        if len(control) == 0 or len(mine) == 0:
            continue
        mean = difference_interval(mine, control, "mean", seed=seed)
        iqm = difference_interval(mine, control, "iqm", seed=seed)
        rows.append({"method": method, "measure": measure, "seeds": len(mine),
                     "control_seeds": len(control),
                     "mean_diff": mean.estimate, "mean_low": mean.low, "mean_high": mean.high,
                     "iqm_diff": iqm.estimate, "iqm_low": iqm.low, "iqm_high": iqm.high,
                     "p_improvement": probability_of_improvement(mine, control)})
    return pd.DataFrame(rows)


def verdict(table: pd.DataFrame, across: pd.DataFrame, targets: Targets = Targets(),
            planned: int | None = None) -> list[str]:
    """What holds and what does not, in words generated from the numbers; with `planned`
    seeds per method, a method with seeds to go is "open" unless the outcome is settled."""
    lines = []
    for method, rows in table.groupby("method", sort=False):
        n, met = len(rows), int(rows.meets.sum())
        if method == CONTROL:
            lines.append(f"- FastApp: {met} of {n} seeds within {targets.fastapp_to_scripted} "
                         "of the scripted reach's trajectory ratio and safe "
                         f"(success ≥ {targets.success_min:.0%}, collisions ≤ "
                         f"{targets.collision_max:.0%}).")
            continue
        ok = met >= targets.seeds_needed
        left = max(0, (planned or n) - n)
        state = ("holds" if ok else "does not hold" if met + left < targets.seeds_needed
                 else f"open, {left} seed(s) to go")
        lines.append(f"- {method}: {met} of {n} seeds meet every per-seed target "
                     f"(needed {targets.seeds_needed}) — {state}.")
    for _, r in across.iterrows():
        if math.isnan(r.iqm_low):
            lines.append(f"- {r.method}: IQM difference {r.iqm_diff:+.3f}; no interval yet "
                         f"({r.seeds} seed against {r.control_seeds}: the bootstrap needs "
                         "two of each).")
            continue
        ok = r.iqm_low > targets.iqm_low_min
        lines.append(f"- {r.method}: IQM difference {r.iqm_diff:+.3f} [95 % CI {r.iqm_low:+.3f}, "
                     f"{r.iqm_high:+.3f}]; lower end {'above' if ok else 'not above'} "
                     f"+{targets.iqm_low_min}.")
    return lines


def median_seeds(table: pd.DataFrame) -> dict[str, int]:
    """The bundling rule, fixed before any legible seed had finished (docs/methods.md,
    "Across training seeds"): per method, the seed whose difference (a legible method's
    trajectory ratio from the pooled FastApp seeds, FastApp's from the scripted reach) is
    the median of its seeds.
    Sorted by that difference, then by seed, it is the one at index (n - 1) // 2, the lower
    middle for an even count. Not the best one: the best of five shows what a lucky
    retraining gives, the median what a typical one does."""
    chosen = {}
    for method, rows in table.groupby("method", sort=False):
        ordered = rows.sort_values(["trajectory_diff", "seed"])
        chosen[str(method)] = int(ordered.seed.iloc[(len(ordered) - 1) // 2])
    return chosen


class NotComplete(RuntimeError):
    """Bundling needs every seed of every method done."""


def bundle(folder: Path, dest: Path) -> dict[str, int]:
    """Copy each method's median-seed trial (its config, metrics, evaluation, legibility and
    final checkpoint, as the sweep keeps them) to dest/<method>, the layout of the bundled
    policies; returns {method: seed}. Refused while any trial is missing."""
    import shutil

    spec, trials, clips, missing = load_trials(folder)
    if missing:
        raise NotComplete(f"{missing} trial(s) of the sweep are not done: the median of a "
                          "method's seeds needs all of them")
    chosen = median_seeds(per_seed_table(trials, clips))
    # The sweep's place relative to the bundle, so that a committed marker holds on any clone.
    record = {"sweep": os.path.relpath(folder.resolve(), dest.resolve()),
              "rule": "median seed of the trajectory-ratio difference", "seeds": chosen}
    marker = dest / "bundled-from.json"
    if (marker.exists() and json.loads(marker.read_text()) == record
            and all((dest / m).is_dir() for m in chosen)):
        return chosen  # bundled already: a rerun copies nothing (the runs' files keep their times)
    dest.mkdir(parents=True, exist_ok=True)
    for method, seed in chosen.items():
        target = dest / method
        shutil.rmtree(target, ignore_errors=True)
        shutil.copytree(folder / "runs" / trial_name(method, seed), target,
                        ignore=shutil.ignore_patterns("*.lock", "tracks.json"))
    marker.write_text(json.dumps(record, indent=1))
    return chosen


def _plot_profile(table: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    legible = table[table.vs == CONTROL]
    taus = np.linspace(-0.05, max(0.3, float(np.nanmax(legible.trajectory_diff, initial=0.0)) + 0.02), 200)
    for method, rows in legible.groupby("method", sort=False):
        ax.step(taus, performance_profile(rows.trajectory_diff, taus), where="post",
                label=f"{registry.display_name(method)} ({len(rows)} seeds)")
    gain = Targets().trajectory_gain
    ax.axvline(gain, color="grey", ls=":", label=f"target {gain:+.2f}")
    ax.set(xlabel="Bayes trajectory ratio − FastApp (τ)", ylabel="share of seeds above τ",
           title="Performance profile across training seeds", ylim=(-0.02, 1.02))
    ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_fig7(folder: Path, table: pd.DataFrame, path: Path) -> None:
    """Fig. 7 across seeds: per method the median over seeds of the per-update legible
    reward and success rate, with the band from the lowest to the highest seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for method, rows in table.groupby("method", sort=False):
        curves = []
        for trial in rows.trial:
            m = pd.read_csv(folder / "runs" / trial / METRICS_FILE)
            curves.append(m[m.kind == "ppo"].set_index("update")[["legible_reward",
                                                                  "success_rate"]])
        frame = pd.concat(curves, axis=1, keys=range(len(curves)))
        for ax, col in zip(axes, ("legible_reward", "success_rate")):
            values = frame.xs(col, axis=1, level=1)
            line = ax.plot(values.index, values.median(axis=1),
                           label=f"{registry.display_name(method)} (median)")[0]
            ax.fill_between(values.index, values.min(axis=1), values.max(axis=1),
                            color=line.get_color(), alpha=0.2)
    axes[0].set(xlabel="PPO update", ylabel="legible reward per episode",
                title="Legible reward (band: lowest to highest seed)")
    axes[1].set(xlabel="PPO update", ylabel="success rate", title="Success rate")
    axes[0].legend(frameon=False, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


PER_SEED_COLUMNS = ["trial", "success_rate", "collision_rate", "collision_by_seed",
                    "timeout_rate", "path_ratio", "path_x", "trajectory_ratio",
                    "trajectory_diff", "p", "time_ratio", "motion_legibility",
                    "legibility_diff", "train_min", "meets"]


def write_report(folder: Path, targets: Targets = Targets()) -> dict:
    """summary.json, trials.csv, report.md, report.html and figures/ of a sweep folder;
    returns the summary."""
    spec, trials, clips, missing = load_trials(folder)
    figures = folder / "figures"
    figures.mkdir(exist_ok=True)
    md = [f"# Sweep: {', '.join(spec.methods)} × seeds {', '.join(map(str, spec.seeds))}", "",
          f"Study test set: seed {spec.test_seed}, {spec.per_category} per category; random "
          f"scenarios: {spec.episodes} on each of seeds {', '.join(map(str, spec.eval_seeds))}; "
          "observer: Bayes (β 10/m, commit at p ≥ 0.6, no reaction delay).", ""]
    summary: dict = {"trials_done": len(trials), "trials_missing": missing}
    if missing:
        md += [f"**{missing} trial(s) not done yet**: the figures below are of the rest.", ""]
    clock = driver_time(folder)
    if clock is not None:
        runs = clock["segments"]
        summary |= {"driver_wall_s": clock["wall_s"], "driver_runs": len(runs)}
        cpus = sorted({f"{r['cpus']:g}" for r in runs})
        md += [f"Wall time so far: {clock['wall_s'] / 60:.1f} min over {len(runs)} run(s) of "
               f"the driver, on {' or '.join(cpus)} CPUs (`{TIME_FILE}`).", ""]
    if len(trials):
        table = per_seed_table(trials, clips, targets)
        across = pd.concat([across_seeds(table, m) for m in
                            ("trajectory_ratio", "motion_legibility", "path_ratio")],
                           ignore_index=True)
        table.to_csv(folder / "trials.csv", index=False)
        scripted = clips[clips.method == BASELINE]
        md += ["## Per seed", "", markdown_table(table[PER_SEED_COLUMNS].round(4)), ""]
        partial = table[table.train_time_partial].trial.tolist()
        if partial:
            md += [f"train_min of {', '.join(partial)} counts only the last driver session "
                   "(resumed from checkpoints written before they recorded the training "
                   "time).", ""]
        if len(scripted):
            md += [f"Scripted reach on the same test set: trajectory ratio "
                   f"{scripted.trajectory_ratio.mean():.3f}, motion legibility "
                   f"{scripted.motion_legibility.mean():.3f}, path ratio "
                   f"{scripted.path_ratio.mean():.3f}.", ""]
        md += ["## Across seeds (difference from FastApp, 95 % stratified bootstrap)", ""]
        if len(across):
            md += [markdown_table(across.round(4)), ""]
            trajectory = across[across.measure == "trajectory_ratio"]
        else:
            md += ["No legible method and FastApp both have a finished seed yet.", ""]
            trajectory = across
        md += ["## What holds", "",
               *verdict(table, trajectory, targets, planned=len(spec.seeds)), ""]
        chosen = median_seeds(table)
        md += ["## The median seeds (the bundling rule)", "",
               "Per method, the seed whose difference is the median of its seeds "
               "(`median_seeds`); `legible sweep --bundle DIR` copies them once every seed "
               "is done.", ""]
        for method, seed in chosen.items():
            rows = table[table.method == method]
            diff = float(rows[rows.seed == seed].trajectory_diff.iloc[0])
            done = f"{len(rows)} of {len(spec.seeds)} seeds done"
            md.append(f"- {method}: seed {seed} (difference {diff:+.3f}; {done}"
                      + ("" if len(rows) == len(spec.seeds) else ", provisional") + ")")
        md.append("")
        summary["median_seeds"] = chosen
        if len(trajectory):
            _plot_profile(table, figures / "profile.png")
            md += ["![performance profile](figures/profile.png)", ""]
        _plot_fig7(folder, table, figures / "fig7_seeds.png")
        md += ["![Fig. 7 across seeds](figures/fig7_seeds.png)", ""]
        summary |= {"per_seed": json.loads(table.to_json(orient="records")),
                    "across_seeds": json.loads(across.to_json(orient="records"))}
    text = "\n".join(md)
    (folder / "report.md").write_text(text)
    _write_html(folder / "report.html", text)
    (folder / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def _write_html(path: Path, markdown: str) -> None:
    """The report as a plain HTML page (markdown tables as <pre>, images inline)."""
    import html

    body = []
    for block in markdown.split("\n\n"):
        if block.startswith("# "):
            body.append(f"<h1>{html.escape(block[2:])}</h1>")
        elif block.startswith("## "):
            body.append(f"<h2>{html.escape(block[3:])}</h2>")
        elif block.startswith("!["):
            alt, src = block[2:].split("](")
            body.append(f'<img alt="{html.escape(alt)}" src="{html.escape(src.rstrip(")"))}">')
        else:
            body.append(f"<pre>{html.escape(block)}</pre>")
    path.write_text("<!doctype html><meta charset='utf-8'><title>Sweep report</title>"
                    "<body style='font-family:sans-serif;max-width:70em;margin:auto'>"
                    + "\n".join(body) + "</body>")
