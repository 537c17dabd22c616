"""The analysis end to end: tidy files → measures → tables → report, and machine observers."""

import json
import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from scipy import stats as sps

from legible.cli import main
from study.analysis.manifest import ClipTrack, ManifestError, load_clips
from study.analysis.observers import (
    ObserverConfig,
    bayes_guesses,
    goal_posterior,
    guess_strokes,
    load_predictor,
    observe,
)
from study.analysis.report import analyse, counted_likert, write_report
from study.analysis.tidy import RESPONSE_COLUMNS, TidyError, read_strokes, responses_from_strokes
from study.synthetic import make_clips, make_sessions


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A synthetic clip set and sessions written as tidy files."""
    root = tmp_path_factory.mktemp("study")
    manifest = make_clips(per_method=12, seed=1)
    (root / "clips").mkdir()
    manifest.write(root / "clips")
    strokes, views, likert = make_sessions(manifest, participants=12, seed=1)
    strokes.to_csv(root / "strokes.csv", index=False)
    views.to_csv(root / "views.csv", index=False)
    likert.to_csv(root / "likert.csv", index=False)
    responses = responses_from_strokes(strokes, load_clips(root / "clips"), views)
    responses.to_csv(root / "responses.csv", index=False)
    return root, manifest, responses, likert


def test_measures_from_strokes_and_manifest(study):
    root, manifest, responses, _ = study
    clip = manifest.clips[0]
    track = load_clips(root / "clips")[clip.id]
    # motion time is video time minus motion_start_s
    assert track.times[0] == pytest.approx(-clip.motion_start_s)
    strokes = pd.DataFrame([{"participant": "x", "clip": clip.id, "view": 1, "stroke": 1,
                             "start_s": 0.5, "end_s": 1.0, "goal": clip.true_goal, "n_points": 3}])
    row = responses_from_strokes(strokes, {clip.id: track}).iloc[0]
    d = clip.duration_s
    assert row.time_ratio == pytest.approx(1.0 / d)
    at = np.interp(1.0, track.times, track.path_length)
    assert row.trajectory_ratio == pytest.approx(1 - at / np.interp(d, track.times, track.path_length))
    assert row.effective and list(responses.columns) == RESPONSE_COLUMNS


def test_table2_and_table3_match_direct_computation(study):
    _, _, responses, likert = study
    a = analyse(responses, likert)
    eff = responses[responses.effective]
    for method in a.methods:
        x = eff.loc[eff.method == method, "time_ratio"]
        row = a.table2[(a.table2.measure == "time_ratio") & (a.table2.method == method)].iloc[0]
        assert row.n == len(x) and pytest.approx(x.mean()) == row.M
        assert pytest.approx(x.std(ddof=1)) == row.SD and row.Mdn == pytest.approx(x.median())
    # Likert: by default one score per participant and scale, the mean of its two items, of
    # the blocks whose clips were all watched through (the synthetic study interrupts 2 %)
    counted = counted_likert(responses, likert)
    assert 0 < len(counted) < len(likert)
    leg = counted[counted.scale == "legibility"]
    people = leg.groupby(["participant", "method"], as_index=False)["value"].mean()
    for unit, sample in (("participant", people), ("item", leg)):
        b = a if unit == "participant" else analyse(responses, likert, likert_unit="item")
        ref = sps.mannwhitneyu(sample.loc[sample.method == "fastapp", "value"],
                               sample.loc[sample.method == "trajdist", "value"],
                               method="asymptotic")
        row = b.table3[(b.table3.measure == "legibility") & (b.table3.method_a == "fastapp")
                       & (b.table3.method_b == "trajdist")].iloc[0]
        assert row.p == pytest.approx(ref.pvalue) and ref.statistic == row.U
        assert row.p_holm >= row.p
        n = b.table2[(b.table2.measure == "legibility") & (b.table2.method == "fastapp")].n
        assert int(n.iloc[0]) == (sample.method == "fastapp").sum()
    fast = people[people.method == "fastapp"]
    assert fast.participant.nunique() == len(fast) > 0  # n is people
    assert "one score per participant" in a.method_note
    assert f"Based on {responses.participant.nunique()} participant(s)" in a.method_note
    assert "two per participant" in analyse(responses, likert, likert_unit="item").method_note


def test_planted_effects_are_found(study):
    _, _, responses, likert = study
    a = analyse(responses, likert)
    t2 = a.table2.set_index(["measure", "method"])
    assert t2.loc[("trajectory_ratio", "trajdist"), "M"] > t2.loc[("trajectory_ratio", "fastapp"), "M"]
    assert t2.loc[("time_ratio", "trajdist"), "M"] < t2.loc[("time_ratio", "fastapp"), "M"]
    assert a.hypotheses[0].name == "H1" and a.hypotheses[0].verdict == "supported"


def test_hypotheses_need_the_paper_methods(study):
    _, _, responses, likert = study
    a = analyse(responses[responses.method != "effdist"], likert[likert.method != "effdist"])
    assert {h.verdict for h in a.hypotheses} == {"not evaluated"}


def _run(args):
    return CliRunner().invoke(main, ["analyze", *args])


def test_analyze_from_responses_and_from_strokes_agree(study, tmp_path):
    root, *_ = study
    r1 = _run(["--responses", str(root / "responses.csv"), "--likert", str(root / "likert.csv"),
               "--out", str(tmp_path / "a")])
    r2 = _run(["--strokes", str(root / "strokes.csv"), "--views", str(root / "views.csv"),
               "--clips", str(root / "clips"), "--likert", str(root / "likert.csv"),
               "--out", str(tmp_path / "b")])
    assert r1.exit_code == 0 and r2.exit_code == 0, r1.output + r2.output
    for name in ("table2.csv", "table3.csv", "normality.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "a" / name),
                                      pd.read_csv(tmp_path / "b" / name))
    out = tmp_path / "a"
    for name in ("report.md", "report.html", "table2.tex", "table3.tex", "accuracy.csv",
                 "table2_by_category.csv", "correct_over_time.png", "correct_over_time.svg",
                 "box_trajectory_ratio.png", "box_legibility.svg",
                 "box_time_ratio_by_category.png"):
        assert (out / name).stat().st_size > 0, name
    assert list(pd.read_csv(out / "table3.csv").columns) == [
        "measure", "method_a", "method_b", "U", "z", "p", "p_holm", "r"]
    assert "H1" in (out / "report.md").read_text()


def test_analyze_reports_bad_input_without_a_traceback(study, tmp_path):
    root, *_ = study
    bad = tmp_path / "bad.csv"
    bad.write_text("participant,clip\nx,y\n")
    r = _run(["--responses", str(bad), "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and "missing column" in r.output and "Traceback" not in r.output
    r = _run(["--strokes", str(root / "strokes.csv"), "--clips", str(tmp_path), "--out", str(tmp_path)])
    assert r.exit_code == 1 and "no manifest.json" in r.output
    r = _run(["--out", str(tmp_path)])
    assert r.exit_code == 2 and "exactly one" in r.output


def _track(ee, goals, fps=10):
    ee = np.asarray(ee, float)
    t = np.arange(len(ee)) / fps
    path = np.r_[0, np.cumsum(np.linalg.norm(np.diff(ee, axis=0), axis=1))]
    return ClipTrack("c", "m", "middle", 0, float(t[-1]), 0.0, np.asarray(goals, float),
                     t, ee, path)


def test_bayes_posterior_by_hand():
    goals = [[1.0, 0, 0], [-1.0, 0, 0]]
    track = _track([[0, 0, 0], [0.1, 0, 0]], goals)
    post = goal_posterior(track, beta=10.0)
    assert post[0] == pytest.approx([0.5, 0.5])  # symmetric start
    # at Q = (0.1, 0, 0): C = 0.1; C*(Q→G0) = 0.9, C*(Q→G1) = 1.1; C*(S→G) = 1 for both
    # logit0 = -10(0.1 + 0.9) + 10 = 0, logit1 = -10(0.1 + 1.1) + 10 = -2
    assert post[1][0] == pytest.approx(1 / (1 + math.exp(-2)))


def test_observers_guess_with_their_reaction_delay():
    goals = [[1.0, 0, 0], [0, 1.0, 0]]
    ee = [[0.5 * k / 10, 0.3 - 0.03 * k, 0] for k in range(11)]  # from near goal 1 towards goal 0
    track = _track(ee, goals)
    cfg = ObserverConfig(reaction_delay_s=0.3, beta=10.0, threshold=0.6)
    near = guess_strokes(track, "nearest", cfg)
    assert [s["goal"] for s in near] == [1, 0]  # nearest first names goal 1, then switches
    assert near[0]["start_s"] == pytest.approx(0.3)
    guesses = bayes_guesses(track, 10.0, 0.6)
    assert guesses[0] == -1 and guesses[-1] == 0  # waits for confidence, ends on goal 0


def test_analyze_with_an_observer(study, tmp_path):
    root, *_ = study
    r = _run(["--observer", "bayes", "--clips", str(root / "clips"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    t2 = pd.read_csv(tmp_path / "o" / "table2.csv")
    assert set(t2.method) == {"fastapp", "effdist", "trajdist"} and (t2.n > 0).all()
    r = _run(["--observer", "seq2seq", "--clips", str(root / "clips"), "--out", str(tmp_path)])
    assert r.exit_code == 1 and "needs a predictor (--predictor RUN)" in r.output


def test_seq2seq_observer_reads_the_predicted_path(tmp_path):
    """A predictor that learned straight lines sees where a line is going before the tool
    is nearer to that goal than to the others: it guesses earlier than `nearest`."""
    from training.predictor import MotionPredictor

    rng = np.random.default_rng(0)
    lines = []
    for _ in range(60):
        d = rng.normal(size=3)
        lines.append(rng.uniform(-0.5, 0.5, 3) + 0.03 * np.arange(40)[:, None] * d / np.linalg.norm(d))
    predictor = MotionPredictor(seed=0)
    predictor.train(lines, rng, steps=400)
    predictor.save(tmp_path / "p.pt")
    goals = [[1.0, 0, 0], [0, 0.6, 0], [-1.0, 0, 0]]
    ee = [[0.03 * k, 0.45 - 0.0135 * k, 0] for k in range(34)]  # starts by goal 1, heads to 0
    track = _track(ee, goals)
    cfg = ObserverConfig(reaction_delay_s=0.0, predictor=str(tmp_path / "p.pt"))
    seq = guess_strokes(track, "seq2seq", cfg, predictor=load_predictor(cfg.predictor))
    near = guess_strokes(track, "nearest", cfg)
    assert seq[-1]["goal"] == 0 and near[-1]["goal"] == 0 and near[0]["goal"] == 1
    assert seq[-1]["end_s"] < near[-1]["end_s"] - 0.3
    strokes, views = observe([track], "seq2seq", cfg)
    assert list(strokes["goal"]) == [s["goal"] for s in seq] and len(views) == 1


def test_unknown_clip_in_strokes_is_refused(study):
    root, *_ = study
    strokes = read_strokes(root / "strokes.csv").assign(clip="nope")
    with pytest.raises(TidyError, match="no manifest lists"):
        responses_from_strokes(strokes, load_clips(root / "clips"))


def test_garbled_old_and_foreign_manifests_are_refused_clearly(tmp_path, study):
    root, manifest, *_ = study
    good = json.loads((root / "clips" / "manifest.json").read_text())
    assert good["version"] == 2 and "set" in good  # the contract's spelling on disk
    cases = {
        "old": ({k: v for k, v in good.items() if k != "version"},
                "old manifest without a version"),
        "future": ({**good, "version": 3}, "manifest version 3"),
        "foreign": ({"name": "something else"}, "is not a clip manifest"),
        "garbled": ({**good, "clips": [{**good["clips"][0], "true_goal": "left"}]},
                    r"clips\.0\.true_goal"),
    }
    for name, (data, message) in cases.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "manifest.json").write_text(json.dumps(data))
        with pytest.raises(ManifestError, match=message):
            load_clips(tmp_path / name)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "manifest.json").write_text("{not json")
    with pytest.raises(ManifestError, match="not valid JSON"):
        load_clips(tmp_path / "broken")


def test_latex_and_html_escape_every_special_character(study, tmp_path):
    from study.analysis.report import _latex

    frame = pd.DataFrame({"Measure": ["a_b & c 50% #1 {x} ~y ^z \\w $"], "p": [0.0004]})
    tex = _latex(frame, "Descriptive statistics.")
    for escaped in (r"a\_b \& c 50\% \#1 \{x\}", r"\textasciitilde y", r"\textasciicircum z",
                    r"\textbackslash w", r"\$"):
        assert escaped in tex, (escaped, tex)
    assert r"\begin{tabular}{lr}" in tex and r"\caption{Descriptive statistics.}" in tex
    _, _, responses, likert = study
    out = tmp_path / "report"
    write_report(analyse(responses, likert), out, title="<script>alert(1)</script> & co")
    page = (out / "report.html").read_text()
    assert "<script>" not in page and "&lt;script&gt;alert(1)&lt;/script&gt; &amp; co" in page
    assert page.count("<table") >= 5 and "<img src=\"box_trajectory_ratio.svg\"" in page


def test_likert_files_read_on_the_studys_own_scale_and_bad_values_are_named(tmp_path):
    """A 7-point questionnaire (likert_points = 7) reads; a value that is no whole point
    from 1 is refused with its row (the reader once allowed 1-5 only)."""
    from study.analysis.tidy import read_likert

    path = tmp_path / "likert.csv"
    path.write_text("participant,method,item,scale,value\nP1,fastapp,1,legibility,7\n"
                    "P1,fastapp,2,legibility,1\n")
    assert list(read_likert(path).value) == [7, 1]
    path.write_text("participant,method,item,scale,value\nP1,fastapp,1,legibility,3\n"
                    "P1,fastapp,2,legibility,2.5\n")
    with pytest.raises(TidyError, match=r"whole points from 1 \(row 3: 2.5\)"):
        read_likert(path)
    path.write_text("participant,method,item,scale,value\nP1,fastapp,1,legibility,0\n")
    with pytest.raises(TidyError, match=r"row 2: 0"):
        read_likert(path)
