"""Tables II–III of the paper from tidy responses and Likert answers.

Objective measures use the effective responses only (paper §V: "we collected 197, 168 and
208 effective responses"); Likert answers count one score per participant and scale (the
mean of its items) unless the item convention is asked for (LIKERT_UNITS). Pairwise
tests run over every pair of methods in `method_order`, Holm-adjusted within each measure.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from contracts import methods as registry
from contracts.exports import MEASURE_LABELS, OBJECTIVE
from study.analysis.measures import EXCLUSION_REASONS
from study.analysis.stats import describe, holm, normality, rank_sum
from study.config import ALPHA

LABELS = MEASURE_LABELS


def method_order(names) -> list[str]:
    """Registered methods in registry order (the paper's first); others alphabetically."""
    return registry.order(sorted(set(map(str, names))))


display_name = registry.display_name


#: How Likert answers enter Table II–III: "participant" (default) gives one score per
#: participant, method and scale, the mean of the scale's items (observations are then
#: independent people, as the rank-sum test assumes); "item" counts every answer (each
#: participant gives two per scale), the convention of earlier versions.
LIKERT_UNITS = ("participant", "item")


def likert_scores(likert: pd.DataFrame, unit: str = "participant") -> pd.DataFrame:
    """(participant, method, scale, value) per the Likert unit (LIKERT_UNITS)."""
    if unit not in LIKERT_UNITS:
        raise ValueError(f"Likert unit {unit!r}: choose {' or '.join(LIKERT_UNITS)}")
    frame = likert.assign(participant=likert["participant"].astype(str),
                          method=likert["method"].astype(str),
                          scale=likert["scale"].astype(str),
                          value=pd.to_numeric(likert["value"], errors="coerce"))
    if unit == "item":
        return frame[["participant", "method", "scale", "value"]]
    return frame.groupby(["participant", "method", "scale"], as_index=False, sort=True)["value"].mean()


def observations(responses: pd.DataFrame, likert: pd.DataFrame | None,
                 likert_unit: str = "participant") -> pd.DataFrame:
    """Long form: (measure, method, category, participant, value) for every observation that
    counts (the participant for the power analysis, which resamples people)."""
    eff = responses[responses["effective"].astype(bool)]
    parts = [pd.DataFrame({"measure": m, "method": eff["method"].astype(str),
                           "category": eff["category"].astype(str),
                           "participant": eff["participant"].astype(str),
                           "value": pd.to_numeric(eff[m], errors="coerce")})
             for m in OBJECTIVE]
    if likert is not None and len(likert):
        scores = likert_scores(likert, likert_unit)
        parts.append(pd.DataFrame({"measure": scores["scale"], "method": scores["method"],
                                   "category": "", "participant": scores["participant"],
                                   "value": scores["value"]}))
    out = pd.concat(parts, ignore_index=True)
    return out.dropna(subset=["value"])


def _measures_present(obs: pd.DataFrame) -> list[str]:
    present = set(obs["measure"])
    return [m for m in LABELS if m in present]


def table2(obs: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    rows = []
    for measure in _measures_present(obs):
        for method in methods:
            d = describe(obs.loc[(obs.measure == measure) & (obs.method == method), "value"])
            rows.append({"measure": measure, "method": method, **asdict(d)})
    return pd.DataFrame(rows, columns=["measure", "method", "n", "M", "SD", "Mdn"])


def normality_table(obs: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    rows = []
    for measure in _measures_present(obs):
        for method in methods:
            w, p = normality(obs.loc[(obs.measure == measure) & (obs.method == method), "value"])
            rows.append({"measure": measure, "method": method, "W": w, "p": p})
    return pd.DataFrame(rows, columns=["measure", "method", "W", "p"])


def table3(obs: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    rows: list[dict] = []
    for measure in _measures_present(obs):
        sel = obs[obs.measure == measure]
        tests: list[dict] = []
        for a, b in itertools.combinations(methods, 2):
            res = rank_sum(sel.loc[sel.method == a, "value"], sel.loc[sel.method == b, "value"])
            tests.append({"measure": measure, "method_a": a, "method_b": b, "U": res.U,
                          "z": res.z, "p": res.p, "r": res.r})
        for row, p_adj in zip(tests, holm([t["p"] for t in tests])):
            row["p_holm"] = p_adj
        rows.extend(tests)
    return pd.DataFrame(rows, columns=["measure", "method_a", "method_b", "U", "z", "p",
                                       "p_holm", "r"])


def by_category(obs: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    """Table II of the objective measures within each scenario category."""
    frames = []
    for category in sorted(c for c in obs["category"].unique() if c):
        t = table2(obs[obs.category == category], methods)
        frames.append(t.assign(category=category))
    cols = ["category", "measure", "method", "n", "M", "SD", "Mdn"]
    return pd.concat(frames, ignore_index=True)[cols] if frames else pd.DataFrame(columns=cols)


def accuracy_of(responses: pd.DataFrame) -> float:
    """Correct final guesses among the completed views with a guess (NaN without any)."""
    effective = responses["effective"].astype(bool)
    answered = int((effective | (responses["exclusion_reason"] == "incorrect")).sum())
    return float(effective.sum() / answered) if answered else np.nan


def accuracy(responses: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    """Per method: views, effective responses, accuracy among completed guessed views, and
    the count of each exclusion reason (reported beside the tables)."""
    rows = []
    for method in methods:
        r = responses[responses["method"].astype(str) == method]
        reasons = r["exclusion_reason"].dropna().value_counts()
        rows.append({"method": method, "views": len(r),
                     "effective": int(r["effective"].astype(bool).sum()),
                     "accuracy": accuracy_of(r),
                     **{f"excluded_{k}": int(reasons.get(k, 0))
                        for k in EXCLUSION_REASONS}})
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class Hypothesis:
    name: str
    claim: str
    verdict: str  # "supported", "partially supported", "not supported", "not evaluated"
    reason: str


def _mean(t2: pd.DataFrame, measure: str, method: str) -> float:
    row = t2[(t2.measure == measure) & (t2.method == method)]
    return float(row["M"].iloc[0]) if len(row) else np.nan


def pair_p(t3: pd.DataFrame, measure: str, a: str, b: str) -> float:
    """The Holm-adjusted p of Table III for the pair, in either order (NaN: not tested)."""
    row = t3[(t3.measure == measure) & (((t3.method_a == a) & (t3.method_b == b))
                                       | ((t3.method_a == b) & (t3.method_b == a)))]
    return float(row["p_holm"].iloc[0]) if len(row) else np.nan


def hypotheses(t2: pd.DataFrame, t3: pd.DataFrame, alpha: float = ALPHA) -> list[Hypothesis]:
    """The paper's H1 and H2, judged on means (direction) and Holm-adjusted p (significance).

    Both are about the paper's methods (contracts/methods.py `paper_methods`); a study with
    more methods judges them on those, and without them says so."""
    paper = registry.paper_methods()
    control = registry.CONTROL
    legible = [m for m in paper if m != control]
    names = [display_name(m) for m in legible]
    have = set(t2["method"])
    out = []
    h1 = ("H1", f"Legibility is rated higher for both {' and '.join(names)} than for "
                f"{display_name(control)}.")
    ranked = list(reversed(paper))  # the paper expects the order opposite to its listing
    h2 = ("H2", f"Learnability ranks {display_name(ranked[0])} highest, then "
                + ", then ".join(display_name(m) for m in ranked[1:]) + ".")
    if not set(paper) <= have or "legibility" not in set(t2.measure):
        reason = f"needs the methods {', '.join(paper)} and the Likert answers"
        return [Hypothesis(*h1, "not evaluated", reason), Hypothesis(*h2, "not evaluated", reason)]

    wins = []
    for m in legible:
        higher = _mean(t2, "legibility", m) > _mean(t2, "legibility", control)
        p = pair_p(t3, "legibility", m, control)
        wins.append(higher and p < alpha)
    detail = "; ".join(f"{display_name(m)} M = {_mean(t2, 'legibility', m):.2f} vs "
                       f"{display_name(control)} {_mean(t2, 'legibility', control):.2f}, "
                       f"p_holm = {pair_p(t3, 'legibility', m, control):.3g}" for m in legible)
    verdict = "supported" if all(wins) else "partially supported" if any(wins) else "not supported"
    out.append(Hypothesis(*h1, verdict, detail))

    means = [_mean(t2, "learnability", m) for m in ranked]
    ordered = all(a > b for a, b in itertools.pairwise(means))
    pairs = [*itertools.pairwise(ranked), (ranked[0], ranked[-1])]
    significant = [pair_p(t3, "learnability", a, b) < alpha for a, b in pairs]
    if ordered and all(significant):
        verdict = "supported"
    elif ordered or (means[0] > means[-1] and significant[-1]):
        verdict = "partially supported"
    else:
        verdict = "not supported"
    detail = ("M = " + ", ".join(f"{mean:.2f} ({display_name(m)})" for m, mean in
                                 zip(ranked, means))
              + "; p_holm = " + ", ".join(
                  f"{display_name(a)}–{display_name(b)} {pair_p(t3, 'learnability', a, b):.3g}"
                  for a, b in pairs))
    out.append(Hypothesis(*h2, verdict, detail))
    return out
