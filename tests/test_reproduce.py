"""`legible reproduce` end to end (its small run), its resumption, and its parts:
the paper's figures, the comparison, the bots' Likert rule and the power analysis."""

import json
import math
import re
import shutil

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from sqlalchemy import func, select

from app.db import session_factory
from app.models import Participant, Study
from contracts.methods import default_methods
from contracts.names import OBSERVERS
from legible.cli import main
from legible.policies import BUNDLED, BUNDLED_RECIPE, method_recipe
from study.analysis.power import cohen_d, noether_participants, power_table, superiority
from study.bots import Seen, likert_answers
from study.config import PowerConfig
from study.paper import comparison, paper_results
from study.protocol import StudyConfig
from training.run_dir import latest_checkpoint, read_config
from training.train_config import train_config

METHODS = default_methods()

SMALL = ["--per-category", "3", "--participants", "3", "--episodes", "300", "--seed", "0",
         "--power-simulations", "50", "--draft", "--quiet"]


#: The small run's observers: the three machine ones and the paper-calibrated one.
OBSERVED = ["--observers", f"{','.join(OBSERVERS)},calibrated:paper"]


@pytest.fixture(scope="module")
def small_run(demo_run, tmp_path_factory):
    """The small run. The demo rendered the same clips (the bundled policies, seed 0,
    3 scenes per category; practice seed 1000; both drafts), so the clip stage finds them
    and renders none: what this measures is everything after the rendering. Beside the three machine
    observers, bots of the observer calibrated on the paper's Table II (`calibrated:paper`)."""
    out = tmp_path_factory.mktemp("reproduce") / "run"
    (out / "clips").mkdir(parents=True)
    shutil.copytree(demo_run[0] / "clips" / "demo", out / "clips" / "study")
    shutil.copytree(demo_run[0] / "clips" / "practice", out / "clips" / "practice")
    result = CliRunner().invoke(main, ["reproduce", "--out", str(out), *SMALL, *OBSERVED])
    assert result.exit_code == 0, result.output
    return out


def test_the_small_run_reports_every_figure_beside_the_papers(small_run):
    out = small_run
    state = json.loads((out / "reproduce.json").read_text())
    assert state["seed"] == 0
    assert set(state["stage_seconds"]) == {"policies", "evaluate", "clips", "study", "bots",
                                           "analysis"}
    assert set(state["policies"]) == set(METHODS)  # the runs' digests, checked on a rerun
    for method in METHODS:
        ev = json.loads((out / "evaluation" / f"{method}.json").read_text())
        assert ev["episodes"] == 300 and 0.9 <= ev["success_rate"] <= 1.0

    comp = pd.read_csv(out / "comparison.csv")
    assert list(comp.columns) == ["measure", "method", "observer", "paper_M", "paper_SD",
                                  "ours_M", "ours_SD", "n", "ordering_holds"]
    assert len(comp) == 6 * 3 * 4
    assert set(comp.observer) == {"bayes", "nearest", "seq2seq", "calibrated-paper"}
    paper = paper_results()
    for row in comp.itertuples():
        assert (row.paper_M, row.paper_SD) == paper.table2[row.measure][row.method][:2]
        ours = pd.read_csv(out / "analysis" / row.observer / "table2.csv")
        mine = ours[(ours.measure == row.measure) & (ours.method == row.method)].iloc[0]
        assert math.isclose(row.ours_M, mine.M) and row.n == mine.n

    with session_factory(f"sqlite:///{out / 'study.db'}")() as s:
        for observer in ("bayes", "nearest", "seq2seq", "calibrated-paper"):
            study = s.scalar(select(Study).where(Study.name == f"reproduce-{observer}"))
            people = s.scalars(select(Participant).where(Participant.study_id == study.id)).all()
            assert len(people) == 3 and {p.status for p in people} == {"completed"}
            assert study.config["clips_per_category"] == 1  # 3 scenes, 3 blocks

    report = (out / "report.md").read_text()
    for heading in ("What holds and what does not", "Section V: path length",
                    "Table II beside the paper's", "Table III beside the paper's",
                    "Motion legibility of the study's clips",
                    "Time against path: what no observer can change",
                    "Power: participants needed", "Fig. 6", "Fig. 7", "Box plots"):
        assert f"## {heading}" in report
    images = re.findall(r"!\[([^]]*)\]\(([^)]+)\)", report)
    for _, image in images:
        assert (out / image).is_file(), image
    # each box plot says whose it is: the observer's bots and the measure
    boxes = {caption for caption, image in images if "/box_" in image}
    assert "seq2seq bots: Trajectory ratio per method" in boxes and len(boxes) >= 8
    assert "calibrated-paper bots: Time ratio per method" in boxes
    assert '<figcaption>bayes bots: Time ratio per method</figcaption>' in \
        (out / "report.html").read_text()
    assert "×" in report and "paper ×1.41" in report  # the length ratios beside the paper's
    assert (out / "report.html").read_text().count("<table") == 7
    # each method's motion legibility, from the study clips' tracks (Dragan's L)
    from study.analysis.legibility import motion_legibility
    from study.analysis.manifest import load_clips

    tracks = load_clips(out / "clips" / "study").values()
    fastapp = np.mean([motion_legibility(t) for t in tracks if t.method == "fastapp"])
    assert f"| FastApp  | 9       | {fastapp:.3f}" in report


def test_a_rerun_resumes_and_regenerates_the_report_byte_for_byte(small_run):
    out = small_run
    before = {name: (out / name).read_bytes()
              for name in ("report.md", "report.html", "comparison.csv", "power.csv")}
    # as if the run had stopped while the nearest-observer bots played: their sessions
    # are in the database, but their stage is not marked done
    (out / "bots" / "nearest.json").unlink()
    shutil.rmtree(out / "analysis" / "nearest")
    result = CliRunner().invoke(main, ["reproduce", "--out", str(out), *SMALL, *OBSERVED])
    assert result.exit_code == 0, result.output
    with session_factory(f"sqlite:///{out / 'study.db'}")() as s:  # resumed, none new
        assert s.scalar(select(func.count()).select_from(Participant)) == 3 * 4
    for name, data in before.items():
        assert (out / name).read_bytes() == data, name
    bots = json.loads((out / "bots" / "nearest.json").read_text())
    assert [b["finished"] for b in bots] == [True] * 3 and all(b["views"] == 0 for b in bots)

    clash = CliRunner().invoke(main, ["reproduce", "--out", str(out), *SMALL, "--seed", "5"])
    assert clash.exit_code == 1 and "holds a run with --seed 0" in clash.output
    state = json.loads((out / "reproduce.json").read_text())
    (out / "reproduce.json").write_text(json.dumps({**state, "policies": {"fastapp": "0:x"}}))
    other = CliRunner().invoke(main, ["reproduce", "--out", str(out), *SMALL])
    assert other.exit_code == 1 and "made with other policies" in other.output
    (out / "reproduce.json").write_text(json.dumps(state))


def test_reproduce_refuses_a_set_too_small_for_three_blocks(tmp_path):
    r = CliRunner().invoke(main, ["reproduce", "--out", str(tmp_path), "--per-category", "2"])
    assert r.exit_code == 1 and "--per-category must be at least 3" in r.output


def test_the_bundled_policies_are_the_sweeps_median_seeds_of_the_registry_recipe():
    """Each bundled run is the median seed of the committed sweep (the rule, applied to its
    trials.csv here again) and its config.json is what the recipe (the shared options and
    the method's own, contracts/methods.py) gives today at that seed, field for field, so
    `make policies`, `legible sweep` and `legible reproduce --train`, which train by it,
    retrain the same thing."""
    import pandas as pd

    from legible.sweep_report import median_seeds

    marker = json.loads((BUNDLED / "bundled-from.json").read_text())
    sweep = (BUNDLED / marker["sweep"]).resolve()
    assert marker["seeds"] == median_seeds(pd.read_csv(sweep / "trials.csv"))
    for method, own in method_recipe().items():
        stored = read_config(BUNDLED / method)
        fresh = train_config({**BUNDLED_RECIPE, **own, "reward": method,
                              "seed": marker["seeds"][method]})
        assert stored == fresh, method
        assert latest_checkpoint(BUNDLED / method).iteration == fresh.iterations


# -- the paper's figures and the comparison ----------------------------------------------
def test_the_papers_tables_are_transcribed():
    paper = paper_results()
    assert paper.table2["trajectory_ratio"]["trajdist"] == (0.297, 0.223, 0.258)
    assert paper.table2["naturalness"]["fastapp"] == (2.77, 1.09, 3.00)
    assert paper.p("learnability", "effdist", "fastapp") == ".003"
    assert paper.length_ratio["effdist"] == (3.60, 2.67)
    assert paper.ordering("time_ratio") == ["fastapp", "effdist", "trajdist"]
    assert sum(paper.effective_responses.values()) == 197 + 168 + 208


def test_comparison_says_whether_the_ordering_holds():
    rows = [{"measure": "time_ratio", "method": m, "n": 10, "M": v, "SD": 0.1, "Mdn": v}
            for m, v in zip(METHODS, (0.7, 0.5, 0.4))]
    rows += [{"measure": "trajectory_ratio", "method": m, "n": 10, "M": v, "SD": 0.1, "Mdn": v}
             for m, v in zip(METHODS, (0.1, 0.4, 0.3))]  # EffDist above TrajDist: not the paper's
    comp = comparison(pd.DataFrame(rows), "bayes")
    assert comp[comp.measure == "time_ratio"].ordering_holds.tolist() == [True] * 3
    assert comp[comp.measure == "trajectory_ratio"].ordering_holds.tolist() == [False] * 3
    assert comp[comp.measure == "legibility"].ordering_holds.isna().all()  # no data
    assert comp[comp.measure == "legibility"].n.tolist() == [0, 0, 0]


# -- the bots' Likert rule ------------------------------------------------------------------
def test_the_likert_rule_follows_accuracy_timing_and_straightness():
    class NoJitter:  # the rule's jitter fixed at 0
        def choice(self, options, p):
            return 0

    block = [Seen(True, 0.5, 1.0), Seen(True, 0.3, 0.5), Seen(False, 1.0, 0.75),
             Seen(True, 0.1, 0.75)]
    table_i = StudyConfig.model_validate(study_definition()).likert_scales
    answers = likert_answers(block, NoJitter(), table_i)
    # clarity = (3/4 + 1 - 0.475) / 2 = 0.6375 → 1 + 4·0.6375 = 3.55 → 4
    # second half: (1/2 + 1 - 0.55) / 2 = 0.475 → 2.9 → 3; straightness 0.75 → 4
    assert answers == {"q1": 4, "q2": 4, "q3": 3, "q4": 3, "q5": 4, "q6": 4}
    rng = np.random.default_rng(0)
    many = [likert_answers(block, rng, table_i)["q1"] for _ in range(400)]
    assert set(many) == {3, 4, 5} and 0.4 < many.count(4) / 400 < 0.6
    # a study's own questionnaire: answers by each item's scale, on its own points
    # (1 + 6·0.6375 = 4.83 → 5; naturalness 1 + 6·0.75 = 5.5 → 6)
    assert likert_answers(block, NoJitter(), ["naturalness", "legibility"], points=7) == \
        {"q1": 6, "q2": 5}


def study_definition() -> dict:
    return {"name": "x", "clip_sets": ["s"], "methods": ["fastapp"]}


# -- power -----------------------------------------------------------------------------------
def test_effect_sizes_and_the_normal_approximation_by_hand():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 2.0, 5.0])
    # pairs a > b: 3>2, 3>2, 4>2, 4>2 = 4; ties: 2=2 twice = 1 → (4 + 1) / 12
    assert superiority(a, b) == pytest.approx(5 / 12)
    assert cohen_d(a, b) == pytest.approx((2.5 - 3.0) / math.sqrt((3 * 5 / 3 + 2 * 3) / 5))
    # Noether: z = 1.95996 + 0.84162 = 2.80158; p = 0.6, c = ½ → N = z² / (3 · 0.01) = 261.6
    # observations; 15 + 15 per participant → ceil(261.6 / 30) = 9
    assert noether_participants(0.6, 15, 15, 0.05, 0.8) == 9
    assert math.isinf(noether_participants(0.5, 15, 15, 0.05, 0.8))


def test_simulated_and_normal_power_agree_on_a_known_shift():
    rng = np.random.default_rng(1)
    rows = []
    for p in range(40):
        for method, shift in (("fastapp", 0.0), ("effdist", 0.5)):
            for v in rng.normal(shift, 1.0, 10):
                rows.append({"measure": "trajectory_ratio", "method": method,
                             "participant": f"P{p}", "value": v})
    table = power_table(pd.DataFrame(rows), ["fastapp", "effdist"], PowerConfig(simulations=150))
    row = table.iloc[0]
    assert row.d == pytest.approx(-0.5, abs=0.15)
    # d = 0.5 with 10 + 10 observations per participant: about 7 participants either way
    # (the sample's own d, about 0.4 here, asks for a few more)
    assert 4 <= row.needed_normal <= 14 and 4 <= row.needed_simulated <= 14
    assert abs(row.needed_normal - row.needed_simulated) <= 4
    assert row.power_now > 0.99  # 40 participants is plenty
    again = power_table(pd.DataFrame(rows), ["fastapp", "effdist"], PowerConfig(simulations=150))
    assert again.equals(table)  # seeded


def test_an_observer_without_participants_is_dealt_into_pseudo_participants():
    rows = [{"measure": "time_ratio", "method": m, "participant": "bayes", "value": v}
            for m, base in (("fastapp", 0.7), ("effdist", 0.5))
            for v in np.linspace(base - 0.1, base + 0.1, 45)]
    table = power_table(pd.DataFrame(rows), ["fastapp", "effdist"],
                        PowerConfig(simulations=50, clips_per_method=15))
    assert table.iloc[0].participants == 3 and table.iloc[0].per_participant_a == 15


def test_legible_power_reads_responses_and_writes_its_table(tmp_path):
    rng = np.random.default_rng(2)
    rows = []
    for p in range(12):
        for method, shift in (("fastapp", 0.3), ("effdist", 0.45)):
            for k in range(5):
                rows.append({"participant": f"P{p}", "block": 1, "method": method,
                             "category": "middle", "clip": f"{method}-{k}",
                             "view_status": "completed", "duration_s": 5.0,
                             "first_stroke_s": 1.0, "correct_s": 2.0, "final_goal": 1,
                             "true_goal": 1, "idle_time_s": 1.0 + rng.normal(0, 0.1),
                             "time_ratio": 0.5, "trajectory_ratio": shift + rng.normal(0, 0.15),
                             "effective": True, "exclusion_reason": ""})
    responses = tmp_path / "responses.csv"
    pd.DataFrame(rows).to_csv(responses, index=False)
    out = tmp_path / "power.csv"
    r = CliRunner().invoke(main, ["power", "--responses", str(responses), "--simulations", "60",
                                  "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "12 participant(s) in the data; for 80% power at α = 0.05" in r.output
    table = pd.read_csv(out)
    traj = table[table.measure == "trajectory_ratio"].iloc[0]
    assert traj.participants == 12 and traj.per_participant_a == 5
    assert traj.d == pytest.approx(-1.0, abs=0.35) and traj.needed_normal <= 6
    assert "trajectory_ratio  FastApp–EffDist" in r.output
    # every time ratio is 0.5: no spread, so no effect size; said so, never "nan"
    time_row = next(line for line in r.output.splitlines() if line.startswith("time_ratio"))
    assert time_row.split()[2:4] == ["–", "0.50"] and "nan" not in r.output
    assert "d –: undefined (the measure does not vary in the data" in r.output
    bad = CliRunner().invoke(main, ["power", "--simulations", "10"])
    assert bad.exit_code == 2 and "give exactly one of" in bad.output


def test_train_retrains_the_three_policies_by_the_recipe_and_resumes(tmp_path, monkeypatch):
    """--train --seeds 2: the sweep (`legible sweep`'s code, on a local Ray) trains each method
    on seeds 1 and 2 by the recipe's options (here a tiny recipe; the full one takes hours),
    and each method's median seed is what the later stages use; a rerun trains and copies
    nothing again, and the report gives the spread across the seeds."""
    import legible.reproduce as reproduce
    from legible.sweep_report import median_seeds

    monkeypatch.setattr(reproduce, "BUNDLED_RECIPE",
                        {"updates_per_iteration": 1, "envs": 2, "seed": 3, "n_steps": 8,
                         "predictor_steps": 5})
    monkeypatch.setattr(reproduce, "method_recipe",
                        lambda names: {m: {"iterations": 1} for m in names})
    run = reproduce.Reproduction(reproduce.ReproduceConfig(
        tmp_path, train=True, seeds=2, episodes=8, per_category=3, workers=1, progress=False))
    run.policies()
    trials = pd.read_csv(tmp_path / "sweep" / "trials.csv")
    assert sorted(trials.trial) == sorted(f"{m}-s{s}" for m in METHODS for s in (1, 2))
    chosen = median_seeds(trials)
    for method in METHODS:
        config = read_config(tmp_path / "runs" / method)
        assert (config.reward, config.envs, config.ppo.n_steps) == (method, 2, 8)
        assert config.seed == chosen[method]  # the sweep's seed, not the recipe's
        assert latest_checkpoint(tmp_path / "runs" / method).iteration == 1
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("*") if p.is_file()}
    sweep_before = {p: p.stat().st_mtime_ns for p in (tmp_path / "sweep" / "runs").rglob("*")
                    if p.is_file() and p.name != ".lock"}
    run.policies()
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("*")
            if p.is_file()} == before
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "sweep" / "runs").rglob("*")
            if p.is_file() and p.name != ".lock"} == sweep_before
    fact = run.policies_fact()
    assert "2 seed(s) per method" in fact and "across seeds" in fact
    run.check_policies()  # their digests, recorded for every later stage
    assert set(run.state["policies"]) == set(METHODS)
