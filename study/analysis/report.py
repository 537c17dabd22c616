"""`legible analyze`: every table, figure and the report, written to one folder.

Outputs: table2.csv (measure, method, n, M, SD, Mdn), table3.csv (measure,
method_a, method_b, U, z, p, p_holm, r), normality.csv (measure, method, W, p), report.md,
report.html; also table2_by_category.csv, accuracy.csv, table2.tex, table3.tex and the
figures (PNG + SVG).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from jinja2 import Environment, PackageLoader, select_autoescape

from study.analysis import plots
from study.analysis.agreement import Agreement
from study.analysis.agreement import summary as agreement_summary
from study.analysis.measures import UNWATCHED_REASONS
from study.analysis.tables import (
    LABELS,
    OBJECTIVE,
    Hypothesis,
    accuracy,
    by_category,
    display_name,
    hypotheses,
    method_order,
    normality_table,
    observations,
    table2,
    table3,
)
from study.config import ALPHA


@dataclass
class Analysis:
    methods: list[str]
    table2: pd.DataFrame
    table3: pd.DataFrame
    normality: pd.DataFrame
    by_category: pd.DataFrame
    accuracy: pd.DataFrame
    hypotheses: list[Hypothesis]
    observations: pd.DataFrame
    responses: pd.DataFrame
    likert_unit: str = "participant"

    @property
    def method_note(self) -> str:
        """How the tables were computed, as the report states it."""
        return METHOD_NOTE.format(
            participants=self.responses["participant"].nunique(),
            responses=int(self.responses["effective"].astype(bool).sum()),
            likert=LIKERT_NOTES[self.likert_unit])


def counted_likert(responses: pd.DataFrame, likert: pd.DataFrame) -> pd.DataFrame:
    """The Likert answers that count: a participant who failed the attention checks is
    left out whole (their responses by their exclusion reason, their questionnaires
    here), and a block's questionnaire only counts where every clip of the block was
    watched through (no response of it interrupted or unwatched)."""
    failed = set(responses.participant[responses.exclusion_reason == "failed_attention"])
    unseen = responses[responses.exclusion_reason.isin(UNWATCHED_REASONS)]
    blocks = set(zip(unseen.participant.astype(str), unseen.method.astype(str)))
    keep = [p not in failed and (p, m) not in blocks
            for p, m in zip(likert.participant.astype(str), likert.method.astype(str))]
    return likert[keep]


def analyse(responses: pd.DataFrame, likert: pd.DataFrame | None = None,
            alpha: float = ALPHA, likert_unit: str = "participant") -> Analysis:
    methods = method_order(responses["method"].astype(str))
    if likert is not None:
        likert = counted_likert(responses, likert)
    obs = observations(responses, likert, likert_unit)
    t2, t3 = table2(obs, methods), table3(obs, methods)
    return Analysis(methods, t2, t3, normality_table(obs, methods), by_category(obs, methods),
                    accuracy(responses, methods), hypotheses(t2, t3, alpha), obs, responses,
                    likert_unit)


def fmt_value(value, digits: int = 3) -> str:
    if isinstance(value, str):
        return value
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def fmt_p(p: float) -> str:
    if p is None or math.isnan(p):
        return "–"
    return "< .001" if p < 0.001 else f"{p:.3f}".lstrip("0")


def markdown_table(frame: pd.DataFrame) -> str:
    """`frame` as a Markdown table (pandas' `to_markdown`, i.e. tabulate), every cell written
    by `fmt_value` first so that a report's figures have one format wherever they appear."""
    return frame.map(fmt_value).to_markdown(index=False, disable_numparse=True)


def _table2_wide(a: Analysis) -> pd.DataFrame:
    """The paper's layout: one row per measure, M / SD / Mdn per method."""
    rows = []
    for measure in [m for m in LABELS if m in set(a.table2.measure)]:
        row: dict[str, object] = {"Measure": LABELS[measure]}
        for method in a.methods:
            d = a.table2[(a.table2.measure == measure) & (a.table2.method == method)].iloc[0]
            name = display_name(method)
            row[f"{name} M"], row[f"{name} SD"], row[f"{name} Mdn"] = d.M, d.SD, d.Mdn
            row[f"{name} n"] = int(d.n)
        rows.append(row)
    return pd.DataFrame(rows)


def _table3_wide(a: Analysis) -> pd.DataFrame:
    rows = []
    for measure in [m for m in LABELS if m in set(a.table3.measure)]:
        row = {"Measure": LABELS[measure]}
        for t in a.table3[a.table3.measure == measure].itertuples():
            row[f"{display_name(t.method_a)} vs. {display_name(t.method_b)}"] = fmt_p(t.p_holm)
        rows.append(row)
    return pd.DataFrame(rows)


def _latex(frame: pd.DataFrame, caption: str) -> str:
    """A LaTeX table (pandas' writer escapes every special character: & % $ # _ { } ~ ^ \\)."""
    shown = frame.map(fmt_value)
    return shown.to_latex(index=False, caption=caption, position="t", escape=True,
                          column_format="l" + "r" * (len(frame.columns) - 1))


_TEMPLATES = Environment(loader=PackageLoader("study", "templates"),
                         autoescape=select_autoescape(["html", "j2"]))

METHOD_NOTE = ("Based on {participants} participant(s) and {responses} effective responses. "
               "Objective measures over effective responses (completed views with a correct "
               "final guess); {likert} Tests: two-sided Wilcoxon rank-sum (normal "
               "approximation, tie and continuity corrections), effect size r = z/√N, Holm "
               "adjustment within each measure. Shapiro–Wilk p is approximate for n > 5000.")
LIKERT_NOTES = {
    "participant": "each Likert scale counts one score per participant and method (the mean "
                   "of the scale's two items), so n is people.",
    "item": "each Likert answer counts as one observation of its scale (two per participant "
            "and method), so n is answers, not people.",
}


def write_report(a: Analysis, out: str | Path, title: str = "Legibility study",
                 agreements: Sequence[Agreement] = ()) -> dict[str, Path]:
    """Write every output; returns name → path. `agreements`: people against machine
    observers (study/analysis/agreement.py), a section, two tables and a figure more."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    for name, frame in [("table2", a.table2), ("table3", a.table3), ("normality", a.normality),
                        ("table2_by_category", a.by_category), ("accuracy", a.accuracy)]:
        files[name] = out / f"{name}.csv"
        frame.to_csv(files[name], index=False)
    wide2, wide3 = _table2_wide(a), _table3_wide(a)
    files["table2.tex"] = out / "table2.tex"
    files["table2.tex"].write_text(_latex(wide2, "Descriptive statistics."))
    files["table3.tex"] = out / "table3.tex"
    files["table3.tex"].write_text(_latex(wide3, "Pairwise comparisons (Wilcoxon rank-sum, "
                                                 "Holm-adjusted p)."))
    figures: list[Path] = []
    for measure in [m for m in LABELS if m in set(a.observations.measure)]:
        figures += plots.box_strip(a.observations, measure, a.methods, out / f"box_{measure}")
        if measure in OBJECTIVE:
            figures += plots.box_strip(a.observations, measure, a.methods,
                                       out / f"box_{measure}_by_category", by_category=True)
    figures += plots.correct_over_time(a.responses, a.methods, out / "correct_over_time")
    agreed: list[tuple[str, pd.DataFrame]] = []
    if agreements:
        files["agreement"] = out / "agreement.csv"
        pd.concat([r.per_clip.assign(observer=r.observer) for r in agreements]).to_csv(
            files["agreement"], index=False)
        files["agreement_over_time"] = out / "agreement_over_time.csv"
        pd.concat([r.over_time.assign(observer=r.observer) for r in agreements]).to_csv(
            files["agreement_over_time"], index=False)
        figures += plots.agreement_over_time(agreements, out / "agreement")
        files["agreement_summary"] = out / "agreement_summary.csv"
        overall = agreement_summary(agreements)
        overall.to_csv(files["agreement_summary"], index=False)
        agreed.append(("Agreement with machine observers (moments of each view; clips)",
                       overall))
        agreed += [(f"Clips where people and {r.observer} disagree most", r.worst())
                   for r in agreements]
    pngs = [f for f in figures if f.suffix == ".png"]

    sections = [
        ("Table II: descriptive statistics", wide2),
        ("Table III: pairwise comparisons (Holm-adjusted p)", wide3),
        ("Normality (Shapiro–Wilk)", a.normality),
        ("Responses, accuracy and exclusions", a.accuracy),
        ("Objective measures by category", a.by_category),
        *agreed,
    ]
    hyp_md = [f"- **{h.name}** ({h.verdict}): {h.claim} {h.reason}." for h in a.hypotheses]
    md = [f"# {title}", "", a.method_note, "", "## Hypotheses", "", *hyp_md, ""]
    for heading, frame in sections:
        md += [f"## {heading}", "", markdown_table(frame), ""]
    md += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in pngs] + [""]
    files["report.md"] = out / "report.md"
    files["report.md"].write_text("\n".join(md), encoding="utf-8")

    page = _TEMPLATES.get_template("report.html.j2").render(
        title=title, method_note=a.method_note, hypotheses=a.hypotheses,
        sections=[(heading, frame.to_html(index=False, na_rep="–",
                                          float_format=lambda v: f"{v:.3f}"))
                  for heading, frame in sections],
        figures=[{"src": p.with_suffix(".svg").name, "alt": p.stem} for p in pngs])
    files["report.html"] = out / "report.html"
    files["report.html"].write_text(page, encoding="utf-8")
    return files
