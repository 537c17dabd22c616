"""The paper's published figures (study/paper.json) and our numbers beside them.

`legible reproduce` puts every Table II cell of its run next to the paper's, and says per
measure whether the paper's ordering of the methods holds. The figures are transcribed from
the paper's Section V (its citation is in the file), so a reader can check each one.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

import numpy as np
import pandas as pd

from contracts import methods as registry
from contracts.exports import MEASURE_LABELS


@dataclass(frozen=True)
class PaperResults:
    citation: str
    participants: int
    effective_responses: dict[str, int]
    #: measure → method → (M, SD, Mdn)
    table2: dict[str, dict[str, tuple[float, float, float]]]
    #: measure → "a/b" → p as printed ("< .001", ".131")
    table3: dict[str, dict[str, str]]
    #: method → (M, SD) of path length / start–goal distance over 8000 random motions
    length_ratio: dict[str, tuple[float, float]]

    def ordering(self, measure: str) -> list[str]:
        """The methods from the highest mean to the lowest, as the paper measured them."""
        means = self.table2[measure]
        return sorted(means, key=lambda m: -means[m][0])

    def p(self, measure: str, a: str, b: str) -> str:
        pairs = self.table3[measure]
        return pairs.get(f"{a}/{b}", pairs.get(f"{b}/{a}", "–"))


@cache
def paper_results() -> PaperResults:
    raw = json.loads(files("study").joinpath("paper.json").read_text(encoding="utf-8"))
    return PaperResults(
        citation=raw["citation"], participants=raw["participants"],
        effective_responses=raw["effective_responses"],
        table2={k: {m: tuple(v) for m, v in per.items()} for k, per in raw["table2"].items()},
        table3=raw["table3"],
        length_ratio={m: tuple(v) for m, v in raw["length_ratio"].items()})


COMPARISON_COLUMNS = ["measure", "method", "observer", "paper_M", "paper_SD", "ours_M",
                      "ours_SD", "n", "ordering_holds"]


def _ours_ordering(table2: pd.DataFrame, measure: str) -> list[str] | None:
    """Our ranking of the paper's methods (others take no part in its ordering)."""
    paper_methods = registry.paper_methods()
    rows = table2[(table2.measure == measure) & table2.method.isin(paper_methods)]
    if len(rows) < len(paper_methods) or rows["M"].isna().any():
        return None
    return list(rows.sort_values("M", ascending=False, kind="stable")["method"])


def _methods(papers, ours) -> list[str]:
    """The paper's methods, then those only we have, in registry order."""
    return registry.order([*papers, *ours])


def comparison(table2: pd.DataFrame, observer: str) -> pd.DataFrame:
    """One row per (measure, method) of the paper: its M and SD beside ours.

    `ordering_holds` is per measure: whether our methods rank by mean as the paper's do
    (all three, highest to lowest); blank where we lack a method or a measure. A method
    the paper does not have gets a row of ours alone (the paper's cells blank)."""
    paper = paper_results()
    rows = []
    for measure in [m for m in MEASURE_LABELS if m in paper.table2]:
        ours = _ours_ordering(table2, measure)
        holds = None if ours is None else ours == paper.ordering(measure)
        for method in _methods(paper.table2[measure], table2.method):
            pm, psd, _ = paper.table2[measure].get(method, (np.nan, np.nan, np.nan))
            row = table2[(table2.measure == measure) & (table2.method == method)]
            have = len(row) == 1
            rows.append({"measure": measure, "method": method, "observer": observer,
                         "paper_M": pm, "paper_SD": psd,
                         "ours_M": float(row["M"].iloc[0]) if have else np.nan,
                         "ours_SD": float(row["SD"].iloc[0]) if have else np.nan,
                         "n": int(row["n"].iloc[0]) if have else 0,
                         "ordering_holds": holds})
    return pd.DataFrame(rows, columns=COMPARISON_COLUMNS)


def length_ratios(evaluations: dict[str, dict]) -> pd.DataFrame:
    """Section V's path / start–goal ratios beside ours, and each method's ratio to FastApp's
    (the paper: EffDist 1.40×, TrajDist 1.27×)."""
    paper = paper_results()
    rows = []
    for method in _methods(paper.length_ratio, evaluations):
        pm, psd = paper.length_ratio.get(method, (np.nan, np.nan))
        ev = evaluations.get(method, {})
        ours = ev.get("length_ratio_mean", np.nan)
        rows.append({"method": method, "paper_M": pm, "paper_SD": psd,
                     "paper_vs_fastapp": pm / paper.length_ratio["fastapp"][0],
                     "ours_M": ours, "ours_SD": ev.get("length_ratio_sd", np.nan),
                     "ours_vs_fastapp": ours / evaluations.get("fastapp", {}).get(
                         "length_ratio_mean", np.nan),
                     "episodes": ev.get("episodes", 0),
                     "success_rate": ev.get("success_rate", np.nan),
                     "collision_rate": ev.get("collision_rate", np.nan)})
    return pd.DataFrame(rows)
