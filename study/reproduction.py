"""The report of `legible reproduce`: our figures beside the paper's, and what holds.

Pure on what the run left on disk (the analyses per observer, the evaluations, the power
tables), so the report regenerates byte for byte from the same folder.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
from jinja2 import Environment, PackageLoader, select_autoescape

from contracts import methods as registry
from contracts.exports import MEASURE_LABELS, OBJECTIVE
from study.analysis.power import shown
from study.analysis.report import Analysis, fmt_p, fmt_value, markdown_table
from study.analysis.tables import display_name, pair_p
from study.config import ALPHA
from study.paper import comparison, length_ratios, paper_results

#: The paper's own verdicts on its hypotheses (Section V-B).
PAPER_VERDICTS = {"H1": "supported", "H2": "partially supported"}


@dataclass
class Run:
    """What one `legible reproduce` folder holds, as the report reads it."""

    facts: dict[str, object]  # what was run: seed, sizes, policies, stage times
    evaluations: dict[str, dict]  # method → `legible evaluate` summary
    analyses: dict[str, Analysis]  # observer → its bots' analysis
    power: dict[str, pd.DataFrame]  # observer → study.analysis.power.power_table
    #: section → (image path, caption): the caption says what the image shows (which
    #: observer's bots, which measure), as its alt text and under it
    figures: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    #: the study clip set's motions, one row per clip: method, motion_legibility
    motions: pd.DataFrame | None = None


def motion_rows(tracks) -> pd.DataFrame:
    """Dragan & Srinivasa's legibility of every clip's motion (study/analysis/legibility.py):
    a property of the motion itself, beside what the observers read from it; and, for the
    paper's methods, the share of its path still ahead at the paper's mean time ratio
    (study/analysis/paper_fit.py, `path_left`): what any observer settling when the paper's
    people did would leave."""
    from study.analysis.legibility import motion_legibility
    from study.analysis.paper_fit import path_left

    times = {m: v[0] for m, v in paper_results().table2["time_ratio"].items()}
    return pd.DataFrame([{"clip": t.id, "method": t.method,
                          "motion_legibility": motion_legibility(t),
                          "path_left_at_paper_time": path_left(t, times[t.method])
                          if t.method in times else math.nan} for t in tracks])


def _time_against_path(run: Run) -> pd.DataFrame:
    """Per paper method: the path our clips have left at the paper's mean time ratio, beside
    the paper's trajectory ratio (module `write`'s note says what it means)."""
    assert run.motions is not None
    paper = paper_results().table2
    rows = []
    for method in registry.order(run.motions.method):
        if method not in paper["time_ratio"] or "path_left_at_paper_time" not in run.motions:
            continue
        left = run.motions[run.motions.method == method].path_left_at_paper_time
        rows.append({"Method": display_name(method),
                     "paper: time ratio": paper["time_ratio"][method][0],
                     "paper: trajectory ratio": paper["trajectory_ratio"][method][0],
                     "ours at that time ratio: path left": float(left.mean())})
    return pd.DataFrame(rows)


def _motion_table(run: Run) -> pd.DataFrame:
    """Per method: the clips' motion legibility (M, SD) and each observer's bots' mean
    trajectory ratio on the same clips."""
    assert run.motions is not None
    rows = []
    for method in registry.order(run.motions.method):
        m = run.motions[run.motions.method == method].motion_legibility
        row: dict[str, object] = {"Method": display_name(method), "clips": len(m),
                                  "motion legibility (Dragan's L)": f"{m.mean():.3f} ({m.std(ddof=1):.3f})"}
        for observer, a in run.analyses.items():
            t2 = a.table2[(a.table2.measure == "trajectory_ratio") & (a.table2.method == method)]
            row[f"{observer}: trajectory ratio"] = float(t2.M.iloc[0]) if len(t2) else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def comparison_table(run: Run) -> pd.DataFrame:
    """comparison.csv: every Table II cell of the paper beside each observer's."""
    return pd.concat([comparison(a.table2, observer) for observer, a in run.analyses.items()],
                     ignore_index=True)


def _methods(run: Run) -> list[str]:
    """The paper's methods and any others this run has, in registry order."""
    ours = {m for a in run.analyses.values() for m in a.table2.method} | set(run.evaluations)
    return registry.order([*registry.paper_methods(), *ours])


def _pairs(methods) -> list[tuple[str, str]]:
    return list(itertools.combinations(methods, 2))


def _table2_side_by_side(run: Run) -> pd.DataFrame:
    paper = paper_results()
    rows = []
    for measure in MEASURE_LABELS:
        for method in _methods(run):
            digits = 3 if measure.endswith("_ratio") else 2  # as the paper prints them
            cell = paper.table2[measure].get(method)
            row = {"Measure": MEASURE_LABELS[measure], "Method": display_name(method),
                   "paper": "–" if cell is None else f"{cell[0]:.{digits}f} "
                                                      f"({cell[1]:.{digits}f})"}
            for observer, a in run.analyses.items():
                d = a.table2[(a.table2.measure == measure) & (a.table2.method == method)]
                row[observer] = ("–" if d.empty or math.isnan(d.M.iloc[0]) else
                                 f"{d.M.iloc[0]:.{digits}f} ({fmt_value(d.SD.iloc[0], digits)}) "
                                 f"n={int(d.n.iloc[0])}")
            rows.append(row)
    return pd.DataFrame(rows)


def _table3_side_by_side(run: Run) -> pd.DataFrame:
    paper = paper_results()
    rows = []
    for measure in MEASURE_LABELS:
        for x, y in _pairs(_methods(run)):
            row = {"Measure": MEASURE_LABELS[measure],
                   "Pair": f"{display_name(x)} vs. {display_name(y)}",
                   "paper": paper.p(measure, x, y)}
            for observer, a in run.analyses.items():
                row[observer] = fmt_p(pair_p(a.table3, measure, x, y))
            rows.append(row)
    return pd.DataFrame(rows)


def _paper_significant(text: str) -> bool:
    return text.startswith("<") or float(text) < ALPHA


def findings(run: Run) -> list[str]:
    """'What holds and what does not', one sentence per claim, from the numbers."""
    paper = paper_results()
    out = []
    ratios = length_ratios(run.evaluations)
    ratios = ratios[ratios.method.isin(registry.paper_methods())]
    if len(ratios) == len(registry.paper_methods()) and ratios["ours_M"].notna().all():
        ours = {r.method: r.ours_vs_fastapp for r in ratios.itertuples()}
        theirs = {r.method: r.paper_vs_fastapp for r in ratios.itertuples()}
        order_ours = sorted(ours, key=lambda m: -ours[m])
        order_paper = sorted(theirs, key=lambda m: -theirs[m])
        out.append(
            f"Path length / start–goal distance: EffDist ×{ours['effdist']:.2f} and TrajDist "
            f"×{ours['trajdist']:.2f} FastApp's (paper ×{theirs['effdist']:.2f} and "
            f"×{theirs['trajdist']:.2f}); the paper's ordering "
            f"({' > '.join(map(display_name, order_paper))}) "
            + ("holds." if order_ours == order_paper else
               f"does not hold (ours: {' > '.join(map(display_name, order_ours))})."))
    comp = comparison_table(run) if run.analyses else pd.DataFrame()
    for observer, a in run.analyses.items():
        mine = comp[comp.observer == observer]
        holds_for = {m for m in MEASURE_LABELS
                     if mine.loc[mine.measure == m, "ordering_holds"].eq(True).any()}
        held = [label for m, label in MEASURE_LABELS.items() if m in holds_for]
        missed = [label for m, label in MEASURE_LABELS.items() if m not in holds_for]
        out.append(f"{observer} bots: the paper's ordering of the methods holds for "
                   f"{', '.join(held) or 'no measure'}"
                   + (f"; not for {', '.join(missed)}." if missed else "."))
        agree: list[str] = []
        disagree: list[str] = []
        for measure in OBJECTIVE:
            for x, y in _pairs(registry.paper_methods()):
                significant = _paper_significant(paper.p(measure, x, y))
                p = pair_p(a.table3, measure, x, y)
                name = f"{MEASURE_LABELS[measure]} {display_name(x)}–{display_name(y)}"
                if math.isnan(p):
                    continue
                (agree if (p < ALPHA) == significant else disagree).append(
                    f"{name} ({'' if significant else 'not '}significant in the paper, p_holm "
                    f"{fmt_p(p)} here)")
        out.append(f"{observer} bots, Table III's objective measures: {len(agree)} of "
                   f"{len(agree) + len(disagree)} comparisons agree with the paper on "
                   f"significance at α = {ALPHA}"
                   + (f"; they differ on {'; '.join(disagree)}." if disagree else "."))
        for h in a.hypotheses:
            out.append(f"{observer} bots, {h.name}: {h.verdict} (the paper: "
                       f"{PAPER_VERDICTS.get(h.name, '–')}). The bots' Likert answers follow a "
                       "stated rule from their own accuracy and timing: this checks the "
                       "pipeline, not people.")
    return out


def _power_rows(run: Run) -> pd.DataFrame:
    rows = []
    for observer, table in run.power.items():
        for t in table.itertuples():
            if t.measure not in ("trajectory_ratio", "time_ratio", "legibility"):
                continue
            rows.append({"Observer": observer, "Measure": MEASURE_LABELS.get(t.measure, t.measure),
                         "Pair": f"{display_name(t.method_a)} vs. {display_name(t.method_b)}",
                         "d": t.d, "P(A>B)": t.p_superiority,
                         "power now": t.power_now, "participants (normal)": shown(t.needed_normal),
                         "participants (simulated)": shown(t.needed_simulated)})
    return pd.DataFrame(rows)


_TEMPLATES = Environment(loader=PackageLoader("study", "templates"),
                         autoescape=select_autoescape(["html", "j2"]))


def write(run: Run, out: Path) -> dict[str, Path]:
    """report.md, report.html, comparison.csv, length_ratios.csv and power.csv in `out`."""
    paper = paper_results()
    files = {"comparison.csv": out / "comparison.csv",
             "length_ratios.csv": out / "length_ratios.csv", "power.csv": out / "power.csv"}
    comparison_table(run).to_csv(files["comparison.csv"], index=False)
    ratios = length_ratios(run.evaluations)
    ratios.to_csv(files["length_ratios.csv"], index=False)
    power = pd.concat([t.assign(observer=o) for o, t in run.power.items()], ignore_index=True) \
        if run.power else pd.DataFrame()
    power.to_csv(files["power.csv"], index=False)

    facts = pd.DataFrame({"": list(run.facts), "value": [str(v) for v in run.facts.values()]})
    shown_ratios = ratios.assign(method=ratios.method.map(display_name))
    sections = [
        ("What was run", facts, ""),
        ("Section V: path length / start–goal distance", shown_ratios,
         f"{int(ratios.episodes.max())} random motions per method (the paper: 8000). Compare "
         "the multiples of FastApp's, not the values: our policies are residuals over a "
         "scripted, nearly straight reach, so FastApp's path is about the start–goal "
         "distance; the paper's bare policy wandered (its FastApp 2.56 ± 2.40)."),
        ("Table II beside the paper's: M (SD)", _table2_side_by_side(run),
         f"Columns: the paper ({paper.participants} people; "
         + ", ".join(f"{display_name(m)} {n} effective responses"
                     for m, n in paper.effective_responses.items())
         + ") and each observer's bots ("
         + ", ".join(f"{o}: {a.responses.participant.nunique()} bots, "
                     f"{int(a.responses.effective.astype(bool).sum())} effective responses"
                     for o, a in run.analyses.items()) + "). An observer that names a goal "
         "from the motion's first frame (nearest, seq2seq) has its reaction delay as its idle "
         "time on every clip (SD 0); the bayes observer waits until its posterior passes its "
         "threshold, so its idle time varies with the motion."),
        ("Table III beside the paper's: Holm-adjusted p (Wilcoxon rank-sum)",
         _table3_side_by_side(run), "The paper prints its p without saying whether adjusted."),
        *([("Motion legibility of the study's clips", _motion_table(run),
            "Dragan & Srinivasa's L (RSS 2013): the true goal's posterior over the motion, "
            "early confidence weighted most (β as the bayes observer's); a property of the "
            "motion, beside the trajectory ratio each observer's bots read from it.")]
          if run.motions is not None and len(run.motions) else []),
        *([("Time against path: what no observer can change", _time_against_path(run),
            "How much of its path a clip still has ahead at a given share of its time is "
            "the motion's own speed profile. At the paper's mean time ratios our clips have "
            "more path ahead than the paper's people left: the paper's arm covers most of "
            "its path early and slows near the goal, ours moves at a more even speed. So no "
            "observer (calibrated ones included: `legible calibrate --paper`) can match "
            "both the paper's time ratios and its trajectory ratios on these clips; where a "
            "row's last two columns differ, one of the two must be off by about that much.")]
          if run.motions is not None and len(_time_against_path(run)) else []),
        ("Power: participants needed for 80 % power at α = 0.05", _power_rows(run),
         "Rank-sum test, by the normal approximation (Noether) and by resampling the bots; "
         "at the protocol's clips per participant and the exclusion rate seen (study.analysis.power)."),
    ]
    holds = findings(run)
    md = ["# Reproduction of Zhao, Fan et al., Section V", "", f"Paper: {paper.citation}", "",
          "## What holds and what does not", "", *[f"- {line}" for line in holds], ""]
    for heading, frame, note in sections:
        md += [f"## {heading}", ""] + ([note, ""] if note else []) + [markdown_table(frame), ""]
    for heading, images in run.figures.items():
        md += [f"## {heading}", ""]
        for src, caption in images:
            md += [f"![{caption}]({src})", "", f"*{caption}*", ""]
    files["report.md"] = out / "report.md"
    files["report.md"].write_text("\n".join(md), encoding="utf-8")
    page = _TEMPLATES.get_template("reproduce.html.j2").render(
        citation=paper.citation, findings=holds,
        sections=[(h, note, frame.to_html(index=False, na_rep="–",
                                          float_format=lambda v: f"{v:.3f}"))
                  for h, frame, note in sections],
        figures=run.figures)
    files["report.html"] = out / "report.html"
    files["report.html"].write_text(page, encoding="utf-8")
    return files
