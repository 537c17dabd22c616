"""The figures in the README and the docs pages, from the files that hold them.

A figure is written once, by the program that measured it, into a committed file: the
bundled policies' `evaluation.json` and checkpoint state, the sweeps' `trials.csv` and
`summary.json`, the benchmarks' `results/benchmarks/NAME.json`, `results/*.json`. A page
marks where each one stands, and this module fills it in:

- a table between `<!-- table:NAME -->` and `<!-- /table -->`, built by `TABLES[NAME]`;
- a figure in the prose written as `VALUE<!-- fig:NAME -->`, VALUE being `FIGURES[NAME]`.

`python tools/docs_figures.py` (`make figures`) rewrites every page from the files;
`--check` (what tests/test_docs.py runs) fails, naming each place, where a page and a file
differ.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from functools import cache, partial
from pathlib import Path

import pandas as pd

from contracts import methods as registry
from study.analysis.report import markdown_table
from study.config import CALIBRATED_PARAMETERS

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
#: Every page that may carry marks: the README and the docs site's pages.
PAGES = (README, *sorted((ROOT / "docs").glob("*.md")))
RESULTS = ROOT / "results"
POLICIES = ROOT / "policies"
#: The bundled recipe's sweep (one 1.2 s shield look-ahead for every method), which the
#: bundled policies come from.
SWEEP = ROOT / "sweeps" / "bundled"
#: The recipe with a 1.0 s look-ahead for FastApp and EffDist: its sweep, and that sweep
#: trained a second time from scratch.
SHORT_LOOKAHEAD_SWEEP = ROOT / "sweeps" / "lookahead-1.0"
RETRAINED_SWEEP = ROOT / "sweeps" / "timed"

TABLE = re.compile(r"(<!-- table:(\w+) -->\n)(.*?)(<!-- /table -->)", re.S)
FIGURE = re.compile(r"([^\s(]+)<!-- fig:(\w+) -->")


def _json(path: Path) -> dict:
    return json.loads(path.read_text())


def _pct(x: float) -> str:
    return "0 %" if x == 0 else f"{100 * x:.1f} %"


def _policy_state(method: str) -> dict:
    from training.run_dir import latest_checkpoint, read_state

    return read_state(latest_checkpoint(POLICIES / method))


# -- tables --------------------------------------------------------------------------------
def policies_table() -> str:
    """The bundled policies' `legible evaluate` (1,000 scenarios, seed 0) and the scripted
    reach's, from their evaluation files."""
    rows = [(registry.display_name(m), _json(POLICIES / m / "evaluation.json"))
            for m in registry.default_methods() if (POLICIES / m / "evaluation.json").exists()]
    rows.append(("scripted reach (the base)", _json(RESULTS / "scripted_evaluation.json")))
    return _markdown([{
        "policy": name, "success": _pct(e["success_rate"]),
        "collisions": _pct(e["collision_rate"]), "timeouts": _pct(e["timeout_rate"]),
        "duration (s)": f"{e['duration_s_mean']:.2f} ± {e['duration_s_sd']:.2f}",
        "path / start–goal": f"{e['length_ratio_mean']:.3f} ± {e['length_ratio_sd']:.3f}"}
        for name, e in rows])


def _markdown(rows: list[dict]) -> str:
    return markdown_table(pd.DataFrame(rows)) + "\n"


@cache
def _trials() -> pd.DataFrame:
    return pd.read_csv(SWEEP / "trials.csv")


def _p(p: float) -> str:
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}"


def sweep_table() -> str:
    """Every finished trial of the bundled sweep (its trials.csv, as `legible sweep` wrote
    it)."""
    rows = []
    for t in _trials().itertuples():
        by_seed = " / ".join(f"{100 * float(x):.1f}" for x in str(t.collision_by_seed).split(" / "))
        scripted = t.vs == "scripted"
        rows.append({
            "trial": t.trial, "success": _pct(t.success_rate),
            "collisions (101 / 102)": f"{_pct(t.collision_rate)} ({by_seed})",
            "path ×FastApp": "–" if scripted else f"{t.path_x:.2f}",
            "Bayes trajectory ratio": f"{t.trajectory_ratio:.3f}",
            "− FastApp (one-sided p)": (f"{t.trajectory_diff:+.3f} vs scripted" if scripted
                                        else f"{t.trajectory_diff:+.3f} ({_p(t.p)})"),
            "Dragan's L": f"{t.motion_legibility:.3f}",
            "targets": "met" if t.meets else "missed"})
    return _markdown(rows)


def legibility_table(seed: int) -> Callable[[], str]:
    """`benchmarks/legibility.py --seed SEED` on the bundled policies: per method the study
    test set's path ratio, the Bayes observer's ratios, and against FastApp the difference
    with its one-sided p for the Bayes and the seq2seq observer."""
    def table() -> str:
        bench = _json(RESULTS / "benchmarks" / f"legibility_{seed}.json")
        fastapp = bench["methods"].get("fastapp")
        rows = []
        for method, m in bench["methods"].items():
            pair = bench["pairs"].get(f"{method}-fastapp")
            name = "scripted reach" if method == "scripted" else registry.display_name(method)
            path = f"{m['path_ratio']:.3f}"
            if pair:
                path += f" (×{m['path_ratio'] / fastapp['path_ratio']:.2f})"
            rows.append({
                f"seed {seed}": name, "path / start–goal": path,
                "Bayes trajectory ratio": f"{m['bayes']['trajectory_ratio']:.3f}",
                "Bayes time ratio": f"{m['bayes']['time_ratio']:.3f}",
                "− FastApp (p)": _diff(pair, "bayes"),
                "seq2seq observer − FastApp (p)": _diff(pair, "seq2seq"),
                "render skips": _pct(m["skip_rate"])})
        return _markdown(rows)
    return table


def dragan_table() -> str:
    """`benchmarks/dragan.py`: the planner per trust region κ beside the bundled policies on
    one study test set."""
    bench = _json(RESULTS / "benchmarks" / "dragan.json")
    rows = []
    for key, r in bench["rows"].items():
        planner = key.startswith("kappa_")
        name = (f"Dragan, κ = {r['kappa']:g}" + (" (default)" if r["default"] else "")
                if planner else registry.display_name(key))
        diff = ""
        if planner:
            p = r["vs_fastapp"]["p_one_sided"]
            diff = f"{r['trajectory_diff']:+.3f} ({'< 0.001' if p < 0.001 else f'{p:.3f}'})"
        outcomes = (f"{_pct(r['success_rate'])} / {_pct(r['collision_rate'])} "
                    f"({r['episodes']:,})" if "episodes" in r else "")
        rows.append({
            "method": name, "Dragan's L": f"{r['motion_legibility']:.3f}",
            "Bayes trajectory ratio": f"{r['trajectory_ratio']:.3f}",
            "− FastApp (p)": diff, "time ratio": f"{r['time_ratio']:.3f}",
            "path / start–goal": f"{r['path_ratio']:.3f}",
            "duration (s)": f"{r['duration_s']:.1f}",
            "success / collisions (scenarios)": outcomes,
            "C / C₀ executed: median (max)": (f"{r['executed_cost_ratio_median']:.2f} "
                                              f"({r['executed_cost_ratio_max']:.2f})"
                                              if planner else ""),
            "bend kept": f"{r['bend_kept_mean']:.2f}" if planner else "",
            "plan (s): mean (max)": (f"{r['plan_s_mean']:.2f} ({r['plan_s_max']:.2f})"
                                     if planner else "")})
    return _markdown(rows)


#: The views benchmarks/tool_visibility.py compares, in the order the table shows them.
_VIEWS = {"before": "the scene's camera, the tool as thick as it is (before)",
          "without_xray": "this view without the x-ray", "after": "this view (default)"}


def view_table() -> str:
    """`benchmarks/tool_visibility.py`: per scenario seed and view, the tool's fewest
    pixels near the goal over the clips, and the clips that show little of it there."""
    bench = _json(RESULTS / "benchmarks" / "tool_visibility.json")
    rows = []
    for seed, per_view in bench["seeds"].items():
        for view, label in _VIEWS.items():
            f = per_view[view]
            rows.append({"scenario seed (clips)": f"{seed} ({per_view['clips']})",
                         "view": label, "fewest tool px: median clip": f"{f['tool_px_median']:.0f}",
                         "5th percentile": f"{f['tool_px_p5']:.0f}",
                         "worst clip": f"{f['tool_px_min']}",
                         "clips under 50 px": f"{f['clips_tool_under_50px']}",
                         "under 150 px": f"{f['clips_tool_under_150px']}"})
    return _markdown(rows)


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.1f} min"


def reproduce_table(run: str) -> Callable[[], str]:
    """`benchmarks/reproduce.py` (`--full` for "full"): each stage's time and the whole,
    with the load the machine had when it began (what else ran beside it)."""
    def table() -> str:
        from legible.reproduce_report import STAGES

        bench = _json(RESULTS / "benchmarks" / f"reproduce_{run}.json")
        row = {"run": f"{bench['measured'][:10]}, load {bench['load_average_1min_at_start']:.2f}"}
        row |= {stage: _duration(bench["stage_seconds"][stage]) for stage in STAGES}
        row["in all"] = f"**{_duration(bench['total_s'])}** (target {_duration(bench['target_s'])})"
        return _markdown([row])
    return table


def server_load_table() -> str:
    """`benchmarks/server_load.py`, one row per database and worker count it last ran
    with (results/benchmarks/server_load_DB_wN.json)."""
    rows = []
    for path in sorted((RESULTS / "benchmarks").glob("server_load_*_w*.json"),
                       key=lambda p: (p.stem.split("_")[2] != "sqlite", p.stem)):
        b = _json(path)
        rows.append({
            "database": b["database"], "workers": b["workers"],
            "participants": b["participants"],
            "stroke p50 / p99 (ms)": f"{b['stroke_p50_ms']:.1f} / {b['stroke_p99_ms']:.1f}",
            "/api/health p99 (ms)": f"{b['trivial_realistic_p99_ms']:.1f}",
            "full speed (strokes/s)": f"{b['full_speed_strokes_per_s']:.0f}",
            "× /api/health's rate": f"{b['ratio_ingestion_to_trivial']:.2f}",
            "lost / duplicated": f"{b['lost_events']} / {b['duplicate_events']}",
            "load at the end": f"{b['machine']['load_average_1min']:.2f}"})
    return _markdown(rows)


#: The sections of the full run's report that the results page quotes.
REPORT_SECTIONS = ("What holds and what does not", "Section V: path length",
                   "Table II beside the paper's", "Table III beside the paper's")


def report_excerpt() -> str:
    """Those sections of `reproduce --full`'s report (kept by benchmarks/reproduce.py),
    their headings two levels down to sit inside the results page's section."""
    text = (RESULTS / "benchmarks" / "reproduce_full_report.md").read_text()
    parts = re.split(r"^## ", text, flags=re.M)[1:]
    kept = [p for p in parts if p.startswith(REPORT_SECTIONS)]
    return "".join("#### " + p.rstrip("\n") + "\n\n" for p in kept)


def _diff(pair: dict | None, observer: str) -> str:
    if not pair or observer not in pair:
        return ""
    o = pair[observer]
    p = o["p_one_sided"]
    return f"{o['trajectory_ratio_diff']:+.3f} ({'< 0.001' if p < 0.001 else f'{p:.3f}'})"


def _span(values: list[float], fmt: str) -> str:
    return f"{fmt.format(min(values))} – {fmt.format(max(values))}"


def replicate_table() -> str:
    """The bundled recipe's sweep beside the 1.0 s look-ahead recipe's two (its sweep and
    that sweep trained again from scratch): per method and sweep, the seeds that meet the
    targets, the spread of the seeds' differences (a legible method's from the pooled
    FastApp seeds, FastApp's from the scripted reach), the IQM difference with its
    interval, and the spread of paths and collisions (summary.json)."""
    sweeps = {label: sweep for label, sweep in (
        ("1.0 s", SHORT_LOOKAHEAD_SWEEP), ("1.0 s, retrained", RETRAINED_SWEEP),
        ("1.2 s (bundled)", SWEEP))
        if (sweep / "summary.json").exists()}
    per_seed = {label: _json(sweep / "summary.json")["per_seed"] for label, sweep in sweeps.items()}
    rows = []
    for method in registry.paper_methods():
        legible = method != "fastapp"
        for label, sweep in sweeps.items():
            seeds = [t for t in per_seed[label] if t["method"] == method]
            rows.append({
                "method": registry.display_name(method), "sweep": label,
                "seeds meeting the targets": f"{sum(t['meets'] for t in seeds)} of {len(seeds)}",
                "differences": _span([t["trajectory_diff"] for t in seeds], "{:+.3f}"),
                "IQM difference [95 % CI]": (_interval(method, sweep).replace("&nbsp;", " ")
                                             if legible else "– (vs scripted)"),
                "path ×FastApp": _span([t["path_x"] for t in seeds], "{:.2f}") if legible else "–",
                "collisions": _span([100 * t["collision_rate"] for t in seeds], "{:.1f} %")})
    return _markdown(rows)


TABLES: dict[str, Callable[[], str]] = {
    "policies": policies_table, "sweep": sweep_table,
    "legibility_4242": legibility_table(4242), "legibility_2027": legibility_table(2027),
    "dragan": dragan_table, "reproduce_full": reproduce_table("full"),
    "reproduce_small": reproduce_table("small"), "reproduce_report": report_excerpt,
    "server_load": server_load_table, "view": view_table,
    "sweep_replicate": replicate_table}


# -- figures in the prose ------------------------------------------------------------------
def _interval(method: str, sweep: Path = SWEEP) -> str:
    """A legible method's IQM difference from FastApp with its 95 % interval (a sweep's
    summary.json)."""
    rows = [r for r in _json(sweep / "summary.json")["across_seeds"]
            if r["method"] == method and r["measure"] == "trajectory_ratio"]
    if not rows:
        return "–"
    r = rows[0]
    return f"{r['iqm_diff']:+.3f}&nbsp;[{r['iqm_low']:+.3f},&nbsp;{r['iqm_high']:+.3f}]"


def _clock(sweep: Path) -> dict | None:
    """A sweep's driver-time.json (None before its driver first ran)."""
    from legible.sweep_progress import driver_time

    return driver_time(sweep)


def _sweep_min(sweep: Path) -> str:
    """A sweep's wall time so far, over every run of its driver."""
    clock = _clock(sweep)
    return "–" if clock is None else f"{clock['wall_s'] / 60:.0f}"


def _sweep_done(sweep: Path) -> str:
    """How many of a sweep's trials are done, as the sweep itself counts them."""
    from legible.sweep import SPEC_FILE, SweepSpec
    from legible.sweep_progress import trial_status

    spec = SweepSpec.from_json(_json(sweep / SPEC_FILE))
    stages = [trial_status(sweep, spec, *t).stage for t in spec.trials()]
    return f"{stages.count('done')}&nbsp;of&nbsp;{len(stages)}"


def _sweep_runs(sweep: Path) -> str:
    """How many runs of its driver a sweep took (one per session it spanned)."""
    clock = _clock(sweep)
    return "–" if clock is None else str(len(clock["segments"]))


def _trial_min(sweep: Path, method: str) -> str:
    """The range of a method's training times in a sweep (on one core, over every session:
    each trial's trial.json)."""
    minutes = [_json(f)["train_wall_s"] / 60
               for f in sorted((sweep / "runs").glob(f"{method}-s*/trial.json"))]
    return "–" if not minutes else f"{min(minutes):.1f}–{max(minutes):.1f}"


def _train_min(method: str) -> str:
    """The bundled run's training time (its sweep trial's `trial.json`)."""
    return f"{_json(POLICIES / method / 'trial.json')['train_wall_s'] / 60:.1f}"


def _env_steps(method: str) -> str:
    """The environment steps the bundled run trained on (its last checkpoint's state)."""
    return f"{_policy_state(method)['env_steps']:,}"


def _bundled_seeds() -> str:
    seeds = _json(POLICIES / "bundled-from.json")["seeds"]
    return ",&nbsp;".join(f"{registry.display_name(m)}&nbsp;{s}" for m, s in seeds.items())


def _policies_mb() -> str:
    """What the bundled policies add to the repository (every file under policies/)."""
    size = sum(f.stat().st_size for f in POLICIES.rglob("*") if f.is_file())
    return f"{size / 1e6:.1f}&nbsp;MB"


def _bench(name: str, *keys: str, fmt: str = "{}") -> Callable[[], str]:
    """A figure of a benchmark's last run (results/benchmarks/NAME.json), by the path of
    keys that leads to it."""
    def figure() -> str:
        value = _json(RESULTS / "benchmarks" / f"{name}.json")
        for key in keys:
            value = value[key]
        return fmt.format(value)
    return figure


#: The calibration's fitted parameters the analysis page quotes (the aim is not in the offline
#: benchmark: it has no strokes' points).
_CAL_PARAMETERS = tuple(p for p in CALIBRATED_PARAMETERS if p != "motor_noise_px")


FIGURES: dict[str, Callable[[], str]] = {
    "cal_studies": _bench("calibration", "recovery", "studies"),
    **{f"cal_held_{p}": _bench("calibration", "recovery", "held", p, fmt="{:.0%}")
       for p in _CAL_PARAMETERS},
    **{f"cal_width_{p}": _bench("calibration", "recovery", "half_width_max", p, fmt="±{:.0%}")
       for p in _CAL_PARAMETERS},
    "cal_median_noise": _bench("calibration", "recovery", "half_width_median", "noise",
                               fmt="±{:.0%}"),
    "cal_width_noise_005": _bench("calibration", "noise_0.05_half_width_median", fmt="±{:.0%}"),
    "cal_width_noise_01": _bench("calibration", "noise_0.1_half_width_median", fmt="±{:.0%}"),
    **{f"cal_seq2seq_held_{p}": _bench("calibration", "seq2seq_recovery", "held", p,
                                       fmt="{:.0%}") for p in _CAL_PARAMETERS if p != "beta"},
    **{f"cal_seq2seq_width_{p}": _bench("calibration", "seq2seq_recovery", "half_width_max", p,
                                        fmt="±{:.0%}") for p in _CAL_PARAMETERS if p != "beta"},
    **{f"paper_fit_{p}": _bench("calibration", "paper", "fitted", p, fmt="{:.3g}")
       for p in _CAL_PARAMETERS},
    **{f"seq2seq_paper_fit_{p}": _bench("calibration", "seq2seq_paper", "fitted", p,
                                        fmt="{:.3g}") for p in ("threshold", "reaction_delay_s")},
    **{f"seq2seq_paper_{who}_off_{meas}": _bench("calibration", "seq2seq_paper",
                                                 f"{prefix}off_paper", meas, fmt="{:.3f}")
       for who, prefix in (("calibrated", ""), ("default", "default_"))
       for meas in ("trajectory_ratio", "time_ratio")},
    **{f"paper_{who}_off_{meas}": _bench("calibration", "paper", f"{prefix}off_paper", meas,
                                         fmt="{:.3f}")
       for who, prefix in (("calibrated", ""), ("default", "default_"))
       for meas in ("trajectory_ratio", "time_ratio", "trajectory_ratio_sd", "time_ratio_sd",
                    "accuracy")},
    **{f"paper_left_{m}": _bench("calibration", "paper", "reachable_trajectory_ratio", m,
                                 fmt="{:.2f}") for m in registry.paper_methods()},
    **{f"bundled_sweep_{what}": partial(figure, SWEEP)
       for what, figure in (("min", _sweep_min), ("done", _sweep_done), ("runs", _sweep_runs))},
    **{f"bundled_trial_min_{m}": partial(_trial_min, SWEEP, m) for m in registry.paper_methods()},
    **{f"train_speed_{key}": _bench("train_speed", f"{key}_steps_per_s", fmt="{:,}")
       for key in ("physics", "raw_env", "train")},
    "train_speed_ratio": _bench("train_speed", "ratio", fmt="{:.2f}"),
    "train_speed_physics_ratio": _bench("train_speed", "physics_ratio", fmt="{:.2f}"),
    "env_step_ratio_single": _bench("env_step", "ratio_single", fmt="{:.1f}×"),
    "env_step_ratio_batched": _bench("env_step", "ratio_batched", fmt="{:.1f}×"),
    "env_step_steps_per_s": _bench("env_step", "ours_single_steps_per_s", fmt="{:.0f}"),
    "env_step_fetch_steps_per_s": _bench("env_step", "fetchreach_v4_steps_per_s", fmt="{:.0f}"),
    **{f"{m}_env_steps": partial(_env_steps, m) for m in registry.paper_methods()},
    **{f"{m}_train_min": partial(_train_min, m) for m in registry.paper_methods()},
    "bundled_seeds": _bundled_seeds,
    "policies_mb": _policies_mb,
    "sweep_trials_done": partial(_sweep_done, SWEEP),
    "plain_fps": _bench("render", "pipeline_fps", fmt="{:.1f}"),
    "shadow_fps": _bench("render_shadows", "pipeline_fps", fmt="{:.1f}"),
    "shadow_cost": lambda: "{:.1f}×".format(
        _json(RESULTS / "benchmarks" / "render.json")["pipeline_fps"]
        / _json(RESULTS / "benchmarks" / "render_shadows.json")["pipeline_fps"]),
    **{f"view_{seed}_{view}_{key}": _bench("tool_visibility", "seeds", seed, view, key,
                                             fmt=fmt)
       for seed, views in (("4242", ("before", "after")), ("3131", ("after",)))
       for view in views
       for key, fmt in (("ball_light_min", "{:.2f}"), ("under_tool_shadowed_share", "{:.0%}"))},
    "effdist_iqm": lambda: _interval("effdist"),
    "trajdist_iqm": lambda: _interval("trajdist"),
}


# -- the pages ----------------------------------------------------------------------------
def rendered(text: str) -> str:
    """`text` with every marked table and figure as the files give it."""
    def table(m: re.Match) -> str:
        return m.group(1) + TABLES[m.group(2)]() + m.group(4)

    def figure(m: re.Match) -> str:
        return f"{FIGURES[m.group(2)]()}<!-- fig:{m.group(2)} -->"

    return FIGURE.sub(figure, TABLE.sub(table, text))


def differences(text: str) -> list[str]:
    """Where a page says otherwise than the files, one line per place."""
    out = []
    for m in TABLE.finditer(text):
        if m.group(3) != TABLES[m.group(2)]():
            out.append(f"table {m.group(2)}: the page's differs from its files")
    for m in FIGURE.finditer(text):
        want = FIGURES[m.group(2)]()
        if m.group(1) != want:
            out.append(f"figure {m.group(2)}: page {m.group(1)!r}, files {want!r}")
    return out


def unmarked() -> list[str]:
    """Tables and figures declared here that no page marks (they would be dead code)."""
    text = "".join(page.read_text() for page in PAGES)
    used = {m.group(2) for m in TABLE.finditer(text)} | {m.group(2) for m in FIGURE.finditer(text)}
    return sorted((set(TABLES) | set(FIGURES)) - used)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="say where a page differs from the files; write nothing")
    args = parser.parse_args(argv)
    found = []
    for page in PAGES:
        text = page.read_text()
        if args.check:
            found += [f"{page.relative_to(ROOT)}: {line}" for line in differences(text)]
        elif (new := rendered(text)) != text:
            page.write_text(new)
            print(f"updated {page.relative_to(ROOT)}")
    for line in found:
        print(line, file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
