"""`legible sweep` on a real local Ray: a tiny sweep (2 methods × 2 seeds, one PPO update per
iteration), a driver killed mid-sweep that resumes, a rerun that trains nothing, and the
report's across-seed figures against an independent computation from the trials' files."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from contracts.manifest import Manifest

TINY = ["--methods", "fastapp,effdist", "--seeds", "1-2", "--set", "iterations=2",
        "--set", "updates_per_iteration=1", "--set", "envs=4", "--set", "n_steps=8",
        "--set", "predictor_steps=5", "--episodes", "10", "--per-category", "1",
        "--test-seed", "77", "--max-cpus", "1"]
TRIALS = ["fastapp-s1", "effdist-s1", "fastapp-s2", "effdist-s2"]


def _sweep(out, *extra):
    return [sys.executable, "-m", "legible.cli", "sweep", "--out", str(out), *TINY, *extra]


def _mtimes(folder):
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*") if p.is_file()
            and p.name != ".lock"}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """The tiny sweep, its driver SIGKILLed once the first trial is done, then rerun to the
    end; returns (folder, the done trial's file times before the rerun, rerun output)."""
    out = tmp_path_factory.mktemp("sweep") / "tiny"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    launched = time.monotonic()
    first = subprocess.Popen(_sweep(out), env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300
    while not (out / "runs" / TRIALS[0] / "trial.json").exists():
        assert first.poll() is None, "the sweep ended before its first trial was done"
        assert time.monotonic() < deadline, "the first trial took over 5 minutes"
        time.sleep(0.5)
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    killed_after = time.monotonic() - launched
    clock_at_kill = json.loads((out / "driver-time.json").read_text())
    done_before = {p: t for p, t in _mtimes(out / "runs" / TRIALS[0]).items()}
    left = [t for t in TRIALS if not (out / "runs" / t / "trial.json").exists()]
    assert left, "the driver was killed after every trial was done: nothing to resume"
    from legible.sweep_report import write_report

    partial = write_report(out)  # a sweep still running reports what it has
    partial["report"] = (out / "report.md").read_text()
    rerun = subprocess.run(_sweep(out), env=env, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    partial |= {"clock_at_kill": clock_at_kill, "killed_after": killed_after}
    return out, done_before, rerun.stdout + rerun.stderr, partial


def test_a_killed_sweep_resumes_and_keeps_what_was_done(sweep):
    out, done_before, output, _ = sweep
    for trial in TRIALS:
        run = out / "runs" / trial
        for name in ("config.json", "sweep-evaluation.json", "tracks.json", "legibility.csv",
                     "trial.json", "metrics.csv"):
            assert (run / name).exists(), f"{trial} lacks {name}"
        assert (run / "checkpoints" / "iter-0002" / "state.json").exists()
    # The trial finished before the kill was not touched again.
    assert {p: t for p, t in _mtimes(out / "runs" / TRIALS[0]).items()} == done_before
    assert "trials done" in output and "report" in output


def test_the_driver_time_adds_up_its_runs_and_survives_a_kill(sweep):
    """driver-time.json: the killed run's segment, written at its last poll, within a
    poll (and Ray's start) of the time it ran; the resumed run's segment after it; the
    total their sum, as summary.json and report.md give it."""
    out, _, _, partial = sweep
    killed = partial["clock_at_kill"]["segments"]
    assert len(killed) == 1
    assert partial["killed_after"] - 30 < killed[0]["wall_s"] <= partial["killed_after"]
    clock = json.loads((out / "driver-time.json").read_text())
    first, resumed = clock["segments"]
    assert first == killed[0]
    assert resumed["trials_done"] == len(TRIALS) and resumed["wall_s"] > 0
    assert resumed["started"] >= first["started"] and first["cpus"] == resumed["cpus"] >= 1
    assert clock["wall_s"] == pytest.approx(first["wall_s"] + resumed["wall_s"], abs=0.11)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["driver_wall_s"] == clock["wall_s"] and summary["driver_runs"] == 2
    assert f"{clock['wall_s'] / 60:.1f} min over 2 run(s)" in (out / "report.md").read_text()


def test_a_rerun_of_a_finished_sweep_trains_nothing(sweep):
    out, _, _, _ = sweep
    before = _mtimes(out / "runs")
    clock = (out / "driver-time.json").read_text()
    again = subprocess.run(_sweep(out), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert _mtimes(out / "runs") == before
    assert (out / "driver-time.json").read_text() == clock  # no work, no segment
    assert "4 trials done" in again.stdout


def test_a_sweep_folder_refuses_other_settings(sweep):
    out, _, _, _ = sweep
    other = subprocess.run(_sweep(out, "--episodes", "11"), capture_output=True, text=True,
                           timeout=120)
    assert other.returncode != 0
    assert "other settings (episodes)" in other.stderr


def test_trials_are_run_directories_of_legible_train(sweep):
    """Each trial is what `legible train` writes with the recipe's options."""
    out, _, _, _ = sweep
    config = json.loads((out / "runs" / "effdist-s2" / "config.json").read_text())
    assert config["seed"] == 2 and config["env"]["reward"] == "effdist"
    assert config["iterations"] == 2 and config["envs"] == 4
    assert config["predictor_training"]["steps"] == 5
    # A finished trial keeps its last checkpoint and the predictor its policy acts through.
    ckpts = out / "runs" / "effdist-s2" / "checkpoints"
    assert sorted(p.name for p in ckpts.iterdir()) == ["iter-0001", "iter-0002"]
    assert sorted(p.name for p in (ckpts / "iter-0001").iterdir()) == ["predictor.pt",
                                                                       "state.json"]
    from training.policy import TrainedPolicy

    assert TrainedPolicy(out / "runs" / "effdist-s2").checkpoint.iteration == 2
    tracks = Manifest.read(out / "runs" / "effdist-s2" / "tracks.json")
    assert len(tracks.clips) == 3 and all(c.file == "" for c in tracks.clips)
    assert tracks.clip_set.seed == 77


def test_report_figures_match_an_independent_computation(sweep):
    out, _, _, _ = sweep
    summary = json.loads((out / "summary.json").read_text())
    per_seed = {r["trial"]: r for r in summary["per_seed"]}
    clips = {t: pd.read_csv(out / "runs" / t / "legibility.csv") for t in TRIALS}
    fastapp = pd.concat([clips["fastapp-s1"], clips["fastapp-s2"]])
    for trial in ("effdist-s1", "effdist-s2"):
        mine = clips[trial]
        expected = mine.trajectory_ratio.mean() - fastapp.trajectory_ratio.mean()
        assert per_seed[trial]["trajectory_diff"] == pytest.approx(expected)
        a, b = mine.trajectory_ratio.dropna(), fastapp.trajectory_ratio.dropna()
        p = stats.mannwhitneyu(a, b, alternative="greater", method="asymptotic").pvalue
        assert per_seed[trial]["p"] == pytest.approx(p)
        ev = json.loads((out / "runs" / trial / "sweep-evaluation.json").read_text())
        rates = [s["collision_rate"] for s in ev["per_seed"].values()]
        assert per_seed[trial]["collision_rate"] == pytest.approx(np.mean(rates))
    across = {r["measure"]: r for r in summary["across_seeds"] if r["method"] == "effdist"}
    tr = across["trajectory_ratio"]
    x = np.array([clips[t].trajectory_ratio.mean() for t in ("effdist-s1", "effdist-s2")])
    y = np.array([clips[t].trajectory_ratio.mean() for t in ("fastapp-s1", "fastapp-s2")])
    assert tr["mean_diff"] == pytest.approx(x.mean() - y.mean())
    assert tr["iqm_diff"] == pytest.approx(x.mean() - y.mean())  # 2 seeds: nothing trimmed
    wins = np.mean([(xi > yi) + 0.5 * (xi == yi) for xi in x for yi in y])
    assert tr["p_improvement"] == pytest.approx(wins)
    assert tr["mean_low"] <= tr["mean_diff"] <= tr["mean_high"]
    report = (out / "report.md").read_text()
    assert "## Per seed" in report and "## Across seeds" in report
    for figure in ("profile.png", "fig7_seeds.png"):
        assert (out / "figures" / figure).stat().st_size > 5000


def test_evaluate_tracks_matches_the_rendered_clip_ids(tmp_path):
    """`legible evaluate --tracks` selects and names clips as `legible render` does."""
    from click.testing import CliRunner

    from legible.cli import main
    from training.clips import build_clip_set
    from training.config import RenderConfig
    from training.sources import scripted_source

    tracks = tmp_path / "tracks.json"
    result = CliRunner().invoke(main, ["evaluate", "--controller", "scripted", "--tracks",
                                       str(tracks), "--per-category", "1", "--set-seed", "5"])
    assert result.exit_code == 0, result.output
    got = Manifest.read(tracks)
    rendered = build_clip_set([scripted_source()],
                              "r", tmp_path, per_category=1, seed=5,
                              render=RenderConfig(width=640, height=480))
    assert [c.id for c in got.clips] == [c.id for c in rendered.clips]
    for a, b in zip(got.clips, rendered.clips):
        assert a.frames == b.frames and a.goals_px == b.goals_px and a.n_frames == b.n_frames
    # beside it, each motion's legibility, as the analysis measures it from the tracks
    from study.analysis.legibility import motion_legibility
    from study.analysis.manifest import load_clips

    measured = pd.read_csv(tmp_path / "tracks.legibility.csv")
    by_clip = load_clips(tracks)
    assert list(measured["clip"]) == [c.id for c in got.clips]
    for row in measured.itertuples():
        assert row.motion_legibility == pytest.approx(motion_legibility(by_clip[row.clip]))
        assert 1 / 3 <= row.motion_legibility <= 1
    assert "motion legibility" in result.output


def test_a_sweep_still_running_reports_what_it_has(sweep):
    *_, partial = sweep
    assert partial["trials_done"] >= 1 and partial["trials_missing"] >= 1
    assert "not done yet" in partial["report"] and "## Per seed" in partial["report"]


def test_the_median_seed_is_the_lower_middle_of_the_sorted_differences():
    from legible.sweep_report import median_seeds

    table = pd.DataFrame({
        "method": ["effdist"] * 5 + ["trajdist"] * 4 + ["fastapp"] * 2,
        "seed": [1, 2, 3, 4, 5, 1, 2, 3, 4, 1, 2],
        "trajectory_diff": [0.30, 0.05, 0.12, 0.20, 0.11,   # sorted: 0.05 0.11 [0.12] ...
                            0.15, 0.10, 0.10, 0.40,         # 0.10(s2) [0.10(s3)] 0.15 0.40
                            0.02, -0.01]})                  # [-0.01] 0.02
    assert median_seeds(table) == {"effdist": 3, "trajdist": 3, "fastapp": 2}


def test_bundle_copies_the_median_seeds_and_refuses_an_unfinished_sweep(sweep, tmp_path):
    """`--bundle` on the finished tiny sweep: each method's median trial, as a run the
    policies load from; an unfinished sweep is refused, saying why."""
    import shutil

    from legible.sweep_report import median_seeds
    from training.policy import TrainedPolicy

    out, *_ = sweep
    dest = tmp_path / "policies"
    r = subprocess.run(_sweep(out, "--report-only", "--bundle", str(dest)), capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    chosen = median_seeds(pd.read_csv(out / "trials.csv"))
    assert json.loads((dest / "bundled-from.json").read_text())["seeds"] == chosen
    assert f"effdist seed {chosen['effdist']}" in r.stdout
    for method, seed in chosen.items():
        assert TrainedPolicy(dest / method).train_config.seed == seed
        assert not list((dest / method).glob("*.lock"))
    unfinished = tmp_path / "unfinished"
    shutil.copytree(out, unfinished)
    (unfinished / "runs" / "effdist-s2" / "trial.json").unlink()
    r = subprocess.run(_sweep(unfinished, "--report-only", "--bundle", str(tmp_path / "x")),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "1 trial(s) of the sweep are not done" in r.stderr
    assert not (tmp_path / "x").exists()


def test_the_verdict_is_open_while_the_outcome_can_still_change():
    from legible.sweep_report import verdict

    def table(meets: list[bool]) -> pd.DataFrame:
        return pd.DataFrame({"method": ["effdist"] * len(meets), "meets": meets})

    empty = pd.DataFrame()
    assert "open, 3 seed(s) to go" in verdict(table([True, True]), empty, planned=5)[0]
    assert "does not hold" in verdict(table([False, False]), empty, planned=5)[0]  # 3 left < 4
    assert "holds" in verdict(table([True] * 4), empty, planned=5)[0]
    assert "does not hold" in verdict(table([True, False]), empty)[0]  # no plan: as it is


def test_effdist_takes_fastapps_first_iteration_and_ends_as_if_trained_alone(sweep, tmp_path):
    """Each EffDist trial started from its seed's FastApp iteration 1 (the same config but
    the reward, and Algorithm 1 trains iteration 1 with FastApp) and finished with the
    weights and the log that training it alone gives, bit for bit."""
    import torch
    from stable_baselines3 import PPO

    from legible.sweep import SweepSpec
    from training.joint import train
    from training.run_dir import latest_checkpoint, load_normalizer, start_run
    from training.train_config import train_config

    out = sweep[0]
    for seed in (1, 2):
        took = json.loads((out / "runs" / f"effdist-s{seed}" / "trial.json").read_text())
        gave = json.loads((out / "runs" / f"fastapp-s{seed}" / "trial.json").read_text())
        assert took["first_iteration_from"] == f"fastapp-s{seed}"
        assert gave["first_iteration_from"] is None
    assert not (out / "shared").exists(), "the shared copies outlived the sweep"
    spec = SweepSpec.from_json(json.loads((out / "sweep.json").read_text()))
    alone = tmp_path / "alone"
    start_run(train_config(spec.options("effdist", 1)), alone)
    train(alone, progress=False)
    swept = out / "runs" / "effdist-s1"
    assert (swept / "metrics.csv").read_text() == (alone / "metrics.csv").read_text()
    a, b = latest_checkpoint(swept), latest_checkpoint(alone)
    pa = PPO.load(a.path / "policy.zip", device="cpu").policy.state_dict()
    pb = PPO.load(b.path / "policy.zip", device="cpu").policy.state_dict()
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)
    na, nb = load_normalizer(a), load_normalizer(b)
    assert np.array_equal(na.obs_rms.mean, nb.obs_rms.mean)
    assert np.array_equal(na.obs_rms.var, nb.obs_rms.var)
    qa = torch.load(a.path / "predictor.pt", weights_only=True)
    qb = torch.load(b.path / "predictor.pt", weights_only=True)
    assert qa["net"].keys() == qb["net"].keys()
    assert all(torch.equal(qa["net"][k], qb["net"][k]) for k in qa["net"])
    assert (qa["mean"], qa["std"]) == (qb["mean"], qb["std"])


def test_the_schedule_starts_the_longest_trials_and_a_donor_before_its_takers():
    from legible.sweep import SweepSpec

    spec = SweepSpec(seeds=(1, 2))
    donors = spec.first_iteration_donors()
    # Every method's iteration 1 is FastApp's and the bundled recipe has one shield
    # look-ahead, so a seed's three trials share one, trained by the longest (TrajDist's).
    assert donors == {(m, s): ("trajdist", s) for m in ("fastapp", "effdist") for s in (1, 2)}
    order = spec.schedule()
    assert order == [("trajdist", 1), ("trajdist", 2), ("fastapp", 1), ("effdist", 1),
                     ("fastapp", 2), ("effdist", 2)]
    # A recipe that differs in anything iteration 1 trains with trains its own.
    apart = SweepSpec(seeds=(1,), method_recipe={"trajdist": {"shield_lookahead": 1.0}})
    assert apart.first_iteration_donors() == {("effdist", 1): ("fastapp", 1)}
    # Equal iteration counts: the first in trials() order trains it.
    alike = SweepSpec(seeds=(1,), method_recipe={})
    assert alike.first_iteration_donors() == {("effdist", 1): ("fastapp", 1),
                                              ("trajdist", 1): ("fastapp", 1)}
    assert alike.schedule()[0] == ("fastapp", 1)
