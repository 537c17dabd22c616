"""`legible calibrate`: the observer's commitments the fit uses are the observer's
own, a study's worth of simulated people gives back the parameters they were played with, and
the same holds through the real server, its export and the command line; the paper fit says
what the paper's numbers ask of the motions."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from server_fixtures import SMALL_CROPPED, SMALL_RENDER

from legible.cli import main
from study.analysis import tidy
from study.analysis.calibration import calibrate, first_commitments
from study.analysis.manifest import load_clips
from study.analysis.observers import (
    committed,
    forecast_distances,
    guess_strokes,
    load_predictor,
    observe_people,
    seq2seq_guesses,
)
from study.analysis.paper_fit import fit_paper, settled
from study.config import (
    BotConfig,
    CalibratedObserver,
    CalibrationConfig,
    ObserverConfig,
    PersonNoise,
    read_calibrated,
)
from training.clips import build_clip_set, build_practice_set, build_track_set
from training.sources import scripted_source

#: The person the recovery tests play (the lapse rate near the paper
#: fit's 0.115: with a study's 675 first guesses a binomial rate is known to ±25 % from about
#: 0.1 up, so a smaller one could not meet the width target whatever the fit).
TRUTH = CalibratedObserver(6.0, 0.7, 0.45, PersonNoise(noise=0.12, motor_noise_px=3.0,
                                                       delay_sd_s=0.15))
PAPER_METHODS = ("fastapp", "effdist", "trajdist")


@pytest.fixture(scope="module")
def track_root(tmp_path_factory) -> Path:
    """The bundled policies' study test sets, 5 per category (tracks only, no video)."""
    from legible.policies import policy_sources

    root = tmp_path_factory.mktemp("tracks")
    for source in policy_sources(Path(__file__).parents[1] / "policies"):
        build_track_set([source], root / source.method / "manifest.json", 5, 31)
    return root


@pytest.fixture(scope="module")
def tracks(track_root):
    return load_clips(track_root)


#: The seq2seq observers' predictor: the bundled TrajDist run's.
PREDICTOR = str(Path(__file__).parents[1] / "policies" / "trajdist")
#: TRUTH's person around the seq2seq observer (its β held at the observer's scale).
SEQ2SEQ_TRUTH = CalibratedObserver(ObserverConfig().seq2seq_beta, 0.7, 0.45, TRUTH.person,
                                   observer="seq2seq", predictor=PREDICTOR)


def _observer(observer: str, beta: float, tau: float) -> ObserverConfig:
    if observer == "seq2seq":
        return ObserverConfig(0.0, predictor=PREDICTOR, seq2seq_beta=beta,
                              seq2seq_threshold=tau)
    return ObserverConfig(0.0, beta, tau)


@pytest.mark.parametrize("observer", ["bayes", "seq2seq"])
def test_the_fits_commitments_are_the_observers_first_and_last_guesses(tracks, observer):
    betas, thresholds = np.array([2.0, 6.0, 20.0]), np.array([0.4, 0.7, 0.95])
    chosen = list(tracks.values())[::4]
    predictor = load_predictor(PREDICTOR) if observer == "seq2seq" else None
    first = first_commitments(chosen, betas, thresholds, observer, predictor)
    for c, track in enumerate(chosen):
        last_t, last_g = settled(track, betas, thresholds, observer, predictor)
        for b, beta in enumerate(betas):
            for t, tau in enumerate(thresholds):
                strokes = guess_strokes(track, observer, _observer(observer, beta, tau),
                                        predictor)
                if not strokes:  # never sure: the end of the motion
                    assert first.times[c, b, t] == track.duration_s
                    continue
                assert first.times[c, b, t] == pytest.approx(strokes[0]["end_s"])
                assert first.goals[c, b, t] == strokes[0]["goal"]
                assert last_t[b, t] == pytest.approx(strokes[-1]["end_s"])
                assert last_g[b, t] == strokes[-1]["goal"]


def test_the_seq2seq_commit_rule(tracks):
    """The commit rule by hand; at threshold 0 (the default) the seq2seq observer names the
    goal nearest the forecast at every frame, as it did before it had a threshold, and a
    threshold only ever makes it commit later."""
    p = np.array([[0.5, 0.3, 0.2], [0.3, 0.6, 0.1], [0.2, 0.3, 0.5]])
    assert committed(p, 0.55).tolist() == [-1, 1, 1]
    assert committed(p, 0.0).tolist() == [0, 1, 2]
    predictor = load_predictor(PREDICTOR)
    later = 0
    for track in list(tracks.values())[::5]:
        nearest = forecast_distances(track, *predictor).argmin(axis=1)
        assert (seq2seq_guesses(track, *predictor) == nearest).all()
        default = guess_strokes(track, "seq2seq", ObserverConfig(0.0, predictor=PREDICTOR),
                                predictor)
        assert default  # at threshold 0 it names a goal from the first frame
        waits = guess_strokes(track, "seq2seq", _observer("seq2seq", 20.0, 0.9), predictor)
        if waits:
            assert waits[0]["end_s"] >= default[0]["end_s"]
            later += waits[0]["end_s"] > default[0]["end_s"]
        # (no guess at all: never that sure, which is later still)
    assert later > 0  # the comparison is made, and the threshold does delay some guesses


def _check_recovered(model: CalibratedObserver, truth: CalibratedObserver,
                     parameters: tuple[str, ...]) -> None:
    values = truth.parameters()
    for name in parameters:
        lo, hi = model.intervals[name]
        assert lo <= values[name] <= hi, (name, lo, hi)
        assert (hi - lo) / 2 <= 0.25 * values[name], (name, lo, hi)


def test_fifteen_simulated_people_give_back_their_parameters(tracks):
    """Without the server: one seeded study of 15 people (a session's worth of clips each)
    of known parameters; the fit's intervals hold them and are no wider than ±25 % (the rate
    over studies is benchmarks/calibration.py's). A shifted person is told apart (the fit is
    not just returning its prior)."""
    strokes, _ = observe_people(tracks.values(), TRUTH, participants=15, clips_per_method=15,
                                seed=5)
    fitted = calibrate(strokes, tracks, CalibrationConfig(bootstrap=200))
    _check_recovered(fitted.model, TRUTH, ("beta", "threshold", "reaction_delay_s",
                                           "delay_sd_s", "noise"))
    assert "motor_noise_px" not in fitted.model.intervals  # no points: not fitted
    slow = dataclasses.replace(TRUTH, reaction_delay_s=0.9, threshold=0.85)
    strokes, _ = observe_people(tracks.values(), slow, participants=15, seed=6)
    other = calibrate(strokes, tracks, CalibrationConfig(bootstrap=0)).model
    assert other.intervals["reaction_delay_s"][0] > fitted.model.intervals["reaction_delay_s"][1]
    assert other.intervals["threshold"][0] > fitted.model.intervals["threshold"][1]


def test_fifteen_simulated_people_give_back_a_seq2seq_observer(tracks, track_root, tmp_path):
    """The seq2seq observer (the bundled TrajDist predictor) with TRUTH's person: one seeded
    study of 15 people gives back the threshold, the delay, its SD and the lapses within
    intervals no wider than ±25 %; β is held at the observer's scale (no interval), and a
    later-committing person is told apart. Through the command line, from an export
    folder: the observer file names the seq2seq observer and its predictor, and the bots
    `legible simulate` builds from it play that observer."""
    strokes, _ = observe_people(tracks.values(), SEQ2SEQ_TRUTH, participants=15, seed=5)
    fitted = calibrate(strokes, tracks, CalibrationConfig(bootstrap=200), observer="seq2seq",
                       predictor=PREDICTOR).model
    _check_recovered(fitted, SEQ2SEQ_TRUTH, ("threshold", "reaction_delay_s", "delay_sd_s",
                                             "noise"))
    assert "beta" not in fitted.intervals and fitted.beta == SEQ2SEQ_TRUTH.beta
    later = dataclasses.replace(SEQ2SEQ_TRUTH, threshold=0.85)
    other = calibrate(observe_people(tracks.values(), later, participants=15, seed=6)[0],
                      tracks, CalibrationConfig(bootstrap=0), observer="seq2seq",
                      predictor=PREDICTOR).model
    assert other.intervals["threshold"][0] > fitted.intervals["threshold"][1]

    export = tmp_path / "export"
    export.mkdir()
    strokes.to_csv(export / "strokes.csv", index=False)
    tidy.responses_from_strokes(strokes, tracks).to_csv(export / "responses.csv", index=False)
    out = tmp_path / "seq2seq.json"
    runner = CliRunner()
    args = ["calibrate", "--export", str(export), "--clips", str(track_root), "--out",
            str(out), "--observer", "seq2seq"]
    r = runner.invoke(main, args)
    assert r.exit_code == 2 and "--predictor goes with --observer seq2seq" in r.output
    r = runner.invoke(main, [*args, "--predictor", PREDICTOR, "--bootstrap", "50"])
    assert r.exit_code == 0, r.output
    assert "the seq2seq observer fitted on 15 participants" in r.output
    assert "beta                 20.000   (held, not fitted)" in r.output
    written = json.loads(out.read_text())
    assert written["observer"] == "seq2seq" and written["predictor"] == PREDICTOR
    from legible.commands.analysis import bot_config

    played = bot_config((f"calibrated:{out}",), delay=0.6, predictor=None, noise=0.0,
                        motor_noise_px=0.0, delay_sd_s=0.0, careless=0.0, dropout=0.0)
    assert played.observers == ("seq2seq",)
    assert played.observer_config.predictor == PREDICTOR
    assert played.observer_config.seq2seq_threshold == read_calibrated(str(out)).threshold
    # the dashboard plans without reading files: a seq2seq observer is refused there
    from pydantic import ValidationError

    from study.protocol import StudyConfig

    with pytest.raises(ValidationError, match="seq2seq observer reads its predictor"):
        StudyConfig.model_validate({"name": "s", "title": "S", "clip_sets": ["main"],
                                    "methods": list(PAPER_METHODS),
                                    "power_observer": f"calibrated:{out}"})


@pytest.fixture(scope="module")
def study_clips(tmp_path_factory):
    """Clips for a study of the protocol's size: three methods x 15 scenes per category
    (a participant sees 3 blocks x 3 categories x 5, no scene twice), 160x120 at 15 fps.
    The scripted reach plays every method: the fit needs many scenes, not many planners."""
    root = tmp_path_factory.mktemp("calibration-clips")
    build_clip_set([scripted_source(m) for m in PAPER_METHODS], "study", root,
                   per_category=15, seed=31, render=SMALL_CROPPED, workers=2)
    build_practice_set(root, seed=1031, render=SMALL_RENDER)
    return root


#: How far a single study's estimate may fall from the truth before the test calls the fit
#: broken: about five of its standard errors (benchmarks/calibration.py measured them on 40
#: studies). That each interval holds the truth in 95 % of studies and is at most ±25 % wide
#: is a rate, measured there; one study's coin is not a test.
TOLERANCE = {"beta": 0.4, "threshold": 0.15, "reaction_delay_s": 0.1, "delay_sd_s": 0.2,
             "noise": 0.5, "motor_noise_px": 0.2}


def test_calibrate_recovers_the_bots_of_a_study_through_the_server(tmp_path, study_clips):
    """Recovery, through the real server: 15 bots of known parameters take a
    study of the protocol's size; `legible calibrate` on its export recovers each parameter
    (the aim too, from the strokes' points) within its tolerance, every interval holds its
    estimate; the observer file it writes plays the same person in `legible simulate`'s
    bots. (The server assigns sessions at random, so the data differ from run to run.)"""
    from server_fixtures import bot_study

    bots = BotConfig(("bayes",), TRUTH.observer_config(), TRUTH.person, seed=11)
    _, _, export, _ = bot_study(tmp_path, study_clips, "study", list(PAPER_METHODS), 15,
                                seed=11, behaviour=bots, per_category=5)
    out = tmp_path / "observer.json"
    # 50 resamples: the intervals' coverage and width are the benchmark's (400 by default)
    r = CliRunner().invoke(main, ["calibrate", "--export", str(export), "--clips",
                                  str(study_clips / "study"), "--out", str(out),
                                  "--bootstrap", "50"])
    assert r.exit_code == 0, r.output
    assert "15 participants, 675 views" in r.output
    model = read_calibrated(f"calibrated:{out}")
    truth, fitted = TRUTH.parameters(), model.parameters()
    for name, share in TOLERANCE.items():
        assert abs(fitted[name] - truth[name]) <= share * truth[name], (name, fitted[name])
        lo, hi = model.intervals[name]
        assert lo <= fitted[name] <= hi and hi > lo, (name, lo, hi)
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert json.loads(out.read_text())["fitted_on"]["participants"] == 15
    # `legible simulate --observer calibrated:FILE` builds its bots from the file alone
    from legible.commands.analysis import bot_config

    played = bot_config((f"calibrated:{out}",), delay=0.6, predictor=None, noise=0.0,
                        motor_noise_px=0.0, delay_sd_s=0.0, careless=0.0, dropout=0.0)
    assert played.observers == ("bayes",) and played.person == model.person
    assert played.observer_config == model.observer_config()


def test_calibrate_refuses_what_it_cannot_fit(tmp_path, track_root):
    runner = CliRunner()
    r = runner.invoke(main, ["calibrate", "--clips", str(tmp_path), "--out",
                             str(tmp_path / "o.json")])
    assert r.exit_code == 2 and "exactly one of --export" in r.output
    (tmp_path / "export").mkdir()
    r = runner.invoke(main, ["calibrate", "--export", str(tmp_path), "--clips",
                             str(tmp_path / "export"), "--out", str(tmp_path / "o.json")])
    assert r.exit_code == 1 and "no manifest.json in" in r.output
    r = runner.invoke(main, ["calibrate", "--export", str(tmp_path / "export"), "--clips",
                             str(track_root), "--out", str(tmp_path / "o.json")])
    assert r.exit_code == 1 and "strokes.csv: no such file" in r.output
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "something else"}')
    r = runner.invoke(main, ["simulate", "--url", "http://127.0.0.1:9", "--study", "s",
                             "--clips", str(tmp_path), "--observer", f"calibrated:{bad}"])
    assert r.exit_code == 2 and "not an observer file" in r.output
    r = runner.invoke(main, ["power", "--observer", "calibrated:nonesuch", "--clips",
                             str(tmp_path)])
    assert r.exit_code == 2 and "no such observer file" in r.output and "paper" in r.output


def test_a_calibrated_observer_plays_people_in_analyze_and_power(tmp_path, track_root):
    """`--observer calibrated:FILE`: the analysis and the power planner see simulated
    people with the person's noise (60 of them, a session each: here all 45 clips), not one
    exact observer read as pseudo-participants."""
    path = tmp_path / "person.json"
    path.write_text(json.dumps(TRUTH.to_json()))
    runner = CliRunner()
    r = runner.invoke(main, ["power", "--observer", f"calibrated:{path}", "--clips",
                             str(track_root), "--simulations", "0"])
    assert r.exit_code == 0, r.output
    assert "60 participant(s) in the data;" in r.output
    r = runner.invoke(main, ["analyze", "--observer", f"calibrated:{path}", "--clips",
                             str(track_root), "--out", str(tmp_path / "analysis")])
    assert r.exit_code == 0, r.output
    assert "analysed 2700 responses" in r.output
    effective = int(r.output.split("analysed 2700 responses of ")[1].split(": ")[1].split()[0])
    assert 0.75 * 2700 < effective < 0.95 * 2700  # lapses make some final guesses wrong


def test_the_paper_fit_says_what_the_motions_cannot_give(tracks):
    """The paper fit gets the time ratios' order of the methods and the accuracy near the
    paper's, and reports the trajectory ratio the clips' own speed profile gives at the
    paper's time ratios: below 1 and above 0, from the clips' paths alone."""
    fit = fit_paper(tracks, CalibrationConfig())
    ours = {m: fit.predicted[m]["time_ratio"][0] for m in PAPER_METHODS}
    assert ours["fastapp"] > ours["effdist"] and ours["fastapp"] > ours["trajdist"]
    for m in PAPER_METHODS:
        assert 0 < fit.reachable[m] < 1
        assert abs(fit.predicted[m]["accuracy"][0] - fit.predicted[m]["accuracy"][2]) < 0.15
    assert fit.model.intervals["noise"][0] <= fit.model.person.noise <= \
        fit.model.intervals["noise"][1]
