"""People against machine observers (study/analysis/agreement.py, `legible analyze
--agree-with`): the pure parts against hand-computed values, and a bot study through the
server, scored against the observer its bots play (they agree nearly always) and against
another (clearly less)."""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from server_fixtures import METHODS, bot_study

from legible.cli import main
from study.analysis.agreement import cohen_kappa, goal_at, spearman_interval
from study.analysis.measures import Stroke


def test_the_goal_named_at_each_moment_is_the_last_guess_ended_by_then():
    strokes = [Stroke(0.2, 0.5, 1), Stroke(0.9, 1.1, None), Stroke(1.2, 1.4, 2)]
    times = np.array([0.0, 0.5, 0.6, 1.1, 1.39, 1.4, 3.0])
    assert goal_at(strokes, times).tolist() == [-1, 1, 1, 1, 1, 2, 2]
    assert goal_at([], times).tolist() == [-1] * 7


def test_cohens_kappa_by_hand():
    # p_o = 3/4; marginals a: 1/2, 1/2 and b: 1/4, 3/4, so p_e = 1/8 + 3/8 = 1/2: κ = 1/2
    assert cohen_kappa(np.array([0, 0, 1, 1]), np.array([0, 1, 1, 1])) == pytest.approx(0.5)
    # "no guess yet" is a category: agreeing on it counts
    assert cohen_kappa(np.array([-1, -1, 2, 2]), np.array([-1, -1, 2, 2])) == 1.0
    assert cohen_kappa(np.array([0, 1]), np.array([1, 0])) == pytest.approx(-1.0)
    assert cohen_kappa(np.array([3, 3]), np.array([3, 3])) == 1.0  # one label throughout
    assert math.isnan(cohen_kappa(np.array([]), np.array([])))


def test_spearman_with_fishers_interval():
    x = [0.1, 0.4, 0.35, 0.8, 0.6, 0.2, 0.9, 0.5]
    y = [0.2, 0.5, 0.3, 0.7, 0.65, 0.1, 0.8, 0.45]
    rho, low, high, n = spearman_interval(x, y)
    # ranks of y follow x's except one swap (0.35/0.4 → 0.3/0.5 keeps it): ρ = 1 − 6Σd²/(n(n²−1))
    d2 = sum((a - b) ** 2 for a, b in zip(pd.Series(x).rank(), pd.Series(y).rank()))
    assert rho == pytest.approx(1 - 6 * d2 / (8 * 63)) and n == 8
    half = 1.959964 * 1.06 / math.sqrt(5)
    assert low == pytest.approx(math.tanh(math.atanh(rho) - half), abs=1e-6)
    assert high == pytest.approx(math.tanh(math.atanh(rho) + half), abs=1e-6)
    assert math.isnan(spearman_interval([1, 2, np.nan], [1, 2, 3])[1])  # 2 pairs: no interval


def test_bots_agree_with_their_own_observer_and_less_with_another(tmp_path, clips_root):
    _, _, export, _ = bot_study(tmp_path, clips_root, "main", list(METHODS), bots=6, seed=8)
    out = tmp_path / "agreement"
    r = CliRunner().invoke(main, [
        "analyze", "--responses", str(export / "responses.csv"), "--strokes",
        str(export / "strokes.csv"), "--clips", str(clips_root), "--agree-with",
        "bayes,nearest", "--delay", "0.6", "--out", str(out)])  # the bots' own delay
    assert r.exit_code == 0, r.output
    assert "people against bayes:" in r.output and "people against nearest:" in r.output
    summary = pd.read_csv(out / "agreement_summary.csv").set_index("observer")
    per_clip = pd.read_csv(out / "agreement.csv")
    over_time = pd.read_csv(out / "agreement_over_time.csv")
    kappa = summary.kappa
    assert kappa["bayes"] >= 0.9, summary
    assert kappa["nearest"] <= kappa["bayes"] - 0.2, summary
    assert summary.views.eq(6 * 2 * 3).all()  # every bot's every study clip, practice apart
    # every clip the bots answered, once per observer; the shares are of its views' moments
    assert set(per_clip.observer) == {"bayes", "nearest"}
    assert per_clip.groupby("observer").clip.nunique().eq(2 * 3 * 2).all()
    assert ((per_clip.share >= 0) & (per_clip.share <= 1)).all()
    bayes = per_clip[per_clip.observer == "bayes"].dropna(subset=["observer_ratio"])
    # where the observer ends on the right goal within the motion, the bots' median
    # trajectory ratio per clip is its own (the same guesses; a bot may still settle
    # during the clip's last still frames, where the observer has stopped watching)
    assert len(bayes) >= 8
    assert np.allclose(bayes.people_ratio, bayes.observer_ratio, atol=0.05)
    # at the motion's start nobody has guessed, bots and observers alike: full agreement
    assert over_time[over_time.u == 0].share.eq(1.0).all()
    report = (out / "report.md").read_text()
    assert "## Agreement with machine observers" in report
    assert "## Clips where people and nearest disagree most" in report
    assert (out / "agreement.png").stat().st_size > 10_000


def test_the_results_page_compares_people_with_observers_and_plans_with_a_calibrated_one(
        tmp_path, clips_root):
    """The dashboard's results page: people against the machine observers and
    the study's own calibrated observer, clip by clip; and, with a `power_observer`, the
    participants the calibrated observer plans for, shown before anyone has taken part."""
    from server_fixtures import PASSWORD, client, login

    from app.config import Settings
    from app.db import session_factory
    from app.services.accounts import create_user

    url, config, _, _ = bot_study(tmp_path, clips_root, "main", list(METHODS), bots=6, seed=8,
                                  power_observer="calibrated:paper")
    assert config.power_observer["parameters"]["beta"] > 0  # the file's content, stored
    with session_factory(url)() as s:
        create_user(s, "alice", PASSWORD)
        s.commit()
    c = client(Settings(database_url=url, clips_dir=clips_root, data_dir=tmp_path,
                        secret_key="test"))
    login(c)
    page = c.get(f"/admin/studies/{config.name}/results")
    assert page.status_code == 200
    html = page.text
    agreement = html[html.index('id="agreement"'):]
    for observer in ("bayes", "nearest", "calibrated"):
        assert f"<td>{observer}</td><td>36</td>" in agreement  # 6 bots x 6 study clips
    assert "Where people read the motion least as bayes does" in agreement
    start = html.index('id="planned"')
    planned = html[start:html.index("</section>", start)]
    assert "Planned with the calibrated observer" in planned
    assert "published summaries" in planned  # calibrated:paper (fitted to no people)
    assert planned.count("<tr>") == 3  # a header, the trajectory and the time ratio
    needed = [int(n) for n in re.findall(r"<td>(\d+)</td>\s*<td>", planned)]
    assert len(needed) == 2 or "more than 2000" in planned
    for n in needed:  # 6 bots have taken part: the plan less them
        assert (f"you need {n - 6} more participants" in planned if n > 6
                else "enough participants" in planned)
