"""`legible analyze`, `legible power` and `legible simulate`: the analysis, the planner of a
study's size, and the bots that play participants."""

from __future__ import annotations

import json

import click

from contracts.exports import POINT_COLUMNS
from contracts.names import OBSERVERS
from legible.commands.common import (
    database_session,
    main,
    observer_list,
    one_observer,
)
from study.config import (
    CALIBRATED_OBSERVERS,
    CALIBRATED_PREFIX,
    SIMULATED_PEOPLE,
    BotConfig,
    CalibrationConfig,
    ObserverConfig,
    PowerConfig,
    read_calibrated,
)

#: The defaults that --help shows, from the settings themselves (study/config.py).
OBSERVER, BOTS, POWER = ObserverConfig(), BotConfig(), PowerConfig()
CALIBRATION = CalibrationConfig()


def bot_options(command):
    """--noise, --motor-noise, --delay-sd, --careless and --dropout: how bots err (`legible
    simulate` and `legible reproduce` share them; `bot_config` reads them back)."""
    for flag, field, default, text in reversed((
            ("--noise", "noise", BOTS.person.noise,
             "Probability that a guess goes to a random other goal."),
            ("--motor-noise", "motor_noise_px", BOTS.person.motor_noise_px,
             "SD (px) of a stroke's aim and of its points: a stroke may miss its ball."),
            ("--delay-sd", "delay_sd_s", BOTS.person.delay_sd_s,
             "SD (s) of each guess's time around the reaction delay."),
            ("--careless", "careless", BOTS.careless,
             "Share of bots that guess a random goal at a random time on every clip."),
            ("--dropout", "dropout", BOTS.dropout,
             "Share of bots that leave in the middle of a random block."))):
        command = click.option(flag, field, default=default, show_default=True,
                               help=text)(command)
    return command


def bot_config(observers: tuple[str, ...], delay: float, predictor: str | None, noise: float,
               motor_noise_px: float, delay_sd_s: float, careless: float, dropout: float,
               **rest) -> BotConfig:
    """The bots of `bot_options` (and `rest`: realtime, seed); an observer named
    `calibrated:FILE` brings its fitted parameters and its person's noise, which take the
    place of --delay and the noise options (study/config.py, `CalibratedObserver`)."""
    from study.config import PersonNoise

    bots = BotConfig(observers, ObserverConfig(reaction_delay_s=delay, predictor=predictor),
                     PersonNoise(noise, motor_noise_px, delay_sd_s), careless, dropout, **rest)
    calibrated = [o for o in observers if o.startswith(CALIBRATED_PREFIX)]
    if not calibrated:
        return bots
    if len(observers) > 1:
        raise click.BadParameter("a calibrated observer plays alone; give it without "
                                 "other observers", param_hint="--observer")
    return read_calibrated(calibrated[0]).bots(bots)


#: Where `analyze` and `power` take their responses from (exactly one source).
RESPONSE_SOURCES = [
    click.option("--responses", type=click.Path(dir_okay=False), help="responses.csv (tidy export)."),
    click.option("--strokes", type=click.Path(dir_okay=False),
                 help="strokes.csv: measures are recomputed with the manifests of --clips."),
    click.option("--views", type=click.Path(dir_okay=False),
                 help="Optional views table (participant, clip, view, block, view_status) for "
                      "--strokes."),
    click.option("--observer", callback=one_observer, metavar="|".join(OBSERVERS)
                 + "|calibrated:FILE",
                 help="Let a machine observer watch every clip of --clips instead of people; "
                      "a calibrated one (`legible calibrate`) plays "
                      f"{SIMULATED_PEOPLE} simulated people, each a session's worth of clips, "
                      "with the fitted person's noise."),
    click.option("--clips", type=click.Path(file_okay=False),
                 help="A clip set (or a folder of sets)."),
    click.option("--likert", type=click.Path(dir_okay=False), help="likert.csv (tidy export)."),
    click.option("--db", "db_url", help="Read from the study database (with --study)."),
    click.option("--study", "study_name", help="Study name in the database."),
    click.option("--delay", default=OBSERVER.reaction_delay_s, show_default=True,
                 help="Observer reaction delay (s)."),
    click.option("--beta", default=OBSERVER.beta, show_default=True,
                 help="Bayes observer rationality (1/m)."),
    click.option("--threshold", default=OBSERVER.threshold, show_default=True,
                 help="Bayes observer confidence."),
    click.option("--predictor", type=click.Path(exists=True),
                 help="seq2seq observer: a training run (its latest predictor) or a predictor.pt."),
]


LIKERT_UNIT = click.option(
    "--likert-unit", type=click.Choice(["participant", "item"]), default="participant",
    show_default=True, help="Likert observations: one score per participant and scale (the "
    "mean of its items), or every answer (the item convention).")


def _response_sources(command):
    for option in reversed(RESPONSE_SOURCES):
        command = option(command)
    return command


def _load_responses(responses, strokes, views, observer, clips, likert, db_url, study_name,
                    delay, beta, threshold, predictor):
    """(responses, likert or None) from the one source given (RESPONSE_SOURCES)."""
    from study.analysis import tidy
    from study.analysis.manifest import ManifestError, load_clips
    from study.analysis.observers import observe, observe_people

    sources = [responses is not None, strokes is not None, observer is not None,
               db_url is not None]
    if sum(sources) != 1:
        raise click.UsageError("give exactly one of --responses, --strokes, --observer, --db")
    try:
        if db_url:
            if not study_name:
                raise click.UsageError("--db needs --study NAME")
            return _from_database(db_url, study_name, clips)
        if responses:
            table = tidy.read_responses(responses)
        else:
            if not clips:
                raise click.UsageError("--strokes and --observer need --clips DIR")
            tracks = load_clips(clips)
            if observer and observer.startswith(CALIBRATED_PREFIX):
                stroke_table, view_table = observe_people(tracks.values(),
                                                          read_calibrated(observer))
            elif observer:
                cfg = ObserverConfig(reaction_delay_s=delay, beta=beta, threshold=threshold,
                                     predictor=predictor)
                stroke_table, view_table = observe(tracks.values(), observer, cfg)
            else:
                stroke_table = tidy.read_strokes(strokes)
                view_table = tidy.read_csv(views, ["participant", "clip", "view", "block",
                                                   "view_status"]) if views else None
            table = tidy.responses_from_strokes(stroke_table, tracks, view_table)
        return table, tidy.read_likert(likert) if likert else None
    except (tidy.TidyError, ManifestError, LookupError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc


@main.command()
@_response_sources
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--alpha", default=POWER.alpha, show_default=True,
              help="Significance level for H1/H2.")
@click.option("--title", default="Legibility study", show_default=True)
@click.option("--agree-with", "agree_with", default="", metavar="OBSERVER,...",
              callback=lambda ctx, param, value: observer_list(ctx, param, value)
              if value else (),
              help="Compare people's strokes (--strokes, with the export's --responses "
                   "or alone, and --clips) with these machine observers on the same clips: "
                   "agreement.csv, agreement_over_time.csv, agreement.png and a report "
                   "section.")
@LIKERT_UNIT
def analyze(out, alpha, title, likert_unit, agree_with, **source) -> None:
    """Tables II-III, normality, per-category tables, plots and report (md, html, tex).

    Give exactly one source: --responses, --strokes with --clips, --observer with --clips,
    or --db with --study. With --agree-with, people's strokes (--strokes with --clips; with
    --responses too, whose exclusions then hold) are compared with machine observers
    watching the same clips, moment by moment and clip by clip.
    """
    from study.analysis.report import analyse, write_report

    people = source["strokes"] if agree_with else None
    if people and source["responses"]:  # the export's responses (its exclusions), and its
        source = {**source, "strokes": None}  # strokes for the agreement alone
    table, answers = _load_responses(**source)
    agreements = _agreements(table, agree_with, people, source["clips"], source["delay"],
                             source["beta"], source["threshold"], source["predictor"]) \
        if agree_with else []
    if table.empty:
        raise click.ClickException(
            "no responses to analyse. Pilot sessions are left out of exports by default: "
            "to analyse a pilot, export it with `legible export --include-pilot` (or the "
            "dashboard's ZIP with pilots) and analyse that")
    result = analyse(table, answers, alpha, likert_unit)
    files = write_report(result, out, title, agreements)
    for r in agreements:
        click.echo(f"people against {r.observer}: {r.share:.0%} of moments agree, "
                   f"κ = {r.kappa:.2f}; per clip ρ = {r.rho:.2f} [{r.rho_low:.2f}, "
                   f"{r.rho_high:.2f}] over {len(r.per_clip)} clips")
    click.echo(f"analysed {len(table)} responses of {', '.join(result.methods)}: "
               f"{int(table['effective'].astype(bool).sum())} effective")
    for h in result.hypotheses:
        click.echo(f"{h.name}: {h.verdict}")
    click.echo(f"wrote {len(files)} tables and reports to {out}")


@main.command()
@_response_sources
@click.option("--alpha", default=POWER.alpha, show_default=True,
              help="Two-sided level of the test.")
@click.option("--power", "target", default=POWER.power, show_default=True, help="Power wanted.")
@click.option("--simulations", default=POWER.simulations, show_default=True,
              help="Resampled studies per participant count tried.")
@click.option("--clips-per-method", default=POWER.clips_per_method, show_default=True,
              help="Clips a participant sees per method (the protocol's 3 × 5), for responses "
                   "without participants (a machine observer).")
@click.option("--seed", default=POWER.seed, show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), help="Also write the table as CSV.")
@LIKERT_UNIT
def power(alpha, target, simulations, clips_per_method, seed, out, likert_unit, **source) -> None:
    """Participants a study needs: per measure and pair of methods, the effect size and
    the participants for the wanted power with the rank-sum test, by the normal
    approximation and by resampling participants (both shown).

    Takes its responses as `legible analyze` does: machine observers, a pilot's export,
    or the study's own database so far.
    """
    from study.analysis.power import figure, power_table, shown
    from study.analysis.tables import display_name, method_order, observations
    from study.config import PowerConfig

    table, answers = _load_responses(**source)
    methods = method_order(table["method"].astype(str))
    try:
        config = PowerConfig(alpha, target, simulations, seed, clips_per_method)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from exc
    result = power_table(observations(table, answers, likert_unit), methods, config)
    if out:
        result.to_csv(out, index=False)
    people = table["participant"].nunique()
    click.echo(f"{people} participant(s) in the data"
               + (f" (read as pseudo-participants of {clips_per_method} responses per method)"
                  if people < 2 else "") + f"; for {target:.0%} power at α = {alpha}:")
    click.echo(f"{'measure':<18}{'pair':<22}{'d':>7}{'P(A>B)':>8}{'power now':>11}"
               f"{'normal':>9}{'simulated':>11}")
    for t in result.itertuples():
        pair = f"{display_name(t.method_a)}–{display_name(t.method_b)}"
        click.echo(f"{t.measure:<18}{pair:<22}{figure(t.d):>7}{figure(t.p_superiority):>8}"
                   f"{figure(t.power_now):>11}{shown(t.needed_normal):>9}"
                   f"{shown(t.needed_simulated):>11}")
    if result["d"].isna().any():
        click.echo("d –: undefined (the measure does not vary in the data: no standardised "
                   "effect)")


@main.command()
@click.option("--url", required=True, help="The study server, e.g. http://127.0.0.1:8000.")
@click.option("--study", "study_name", required=True, help="Study name (its /s/NAME page).")
@click.option("--participants", default=10, show_default=True, help="Number of bots.")
@click.option("--clips", required=True, type=click.Path(exists=True, file_okay=False),
              help="The clips folder the server plays from (the bots read the clips' tracks in it).")
@click.option("--observer", "observers", default="bayes", show_default=True,
              callback=observer_list,
              help="How a bot guesses: nearest, bayes or seq2seq; a comma-separated mix is "
                   "dealt out to the bots in turn.")
@bot_options
@click.option("--delay", default=BOTS.observer_config.reaction_delay_s, show_default=True,
              help="Reaction delay (s).")
@click.option("--predictor", type=click.Path(exists=True), help="seq2seq: a run or predictor.pt.")
@click.option("--realtime", is_flag=True, help="Wait out each clip as a person would.")
@click.option("--concurrency", default=20, show_default=True, help="Bots at the same time.")
@click.option("--seed", default=0, show_default=True)
@click.option("--prefix", default="bot", show_default=True,
              help="Recruitment IDs are PREFIX-0000, PREFIX-0001, ... (a rerun with the same "
                   "IDs resumes the bots' sessions).")
@click.option("--token", envvar="LEGIBLE_SIMULATION_TOKEN",
              help="The study's simulation token (its dashboard page shows it); default: "
                   "derived from the server's key where this machine has it "
                   "(LEGIBLE_SECRET_KEY, or LEGIBLE_DATA_DIR's secret_key).")
def simulate(url, study_name, participants, clips, observers, delay, predictor, realtime,
             concurrency, seed, prefix, token, **noise) -> None:
    """Simulated participants: bots that play whole sessions through the HTTP API.

    Each bot answers the Likert items by a stated rule from its own accuracy and timing on
    the block (docs/study.md, "Simulated participants")."""
    import asyncio
    from pathlib import Path

    import httpx
    from tqdm import tqdm

    from study.bots import SimulationError
    from study.bots import simulate as run

    token = token or _local_simulation_token(study_name)
    try:
        config = bot_config(observers, delay, predictor, realtime=realtime, seed=seed, **noise)
        with tqdm(total=participants, unit="bot", desc="simulate") as bar:
            results = asyncio.run(run(url, study_name, participants, Path(clips), config,
                                      token, concurrency, prefix, bar))
    except (SimulationError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    except httpx.HTTPError as exc:
        raise click.ClickException(f"cannot talk to {url}: {exc}") from exc
    views = sum(r.views for r in results)
    strokes = sum(r.strokes for r in results)
    click.echo(json.dumps({"participants": len(results), "views": views, "strokes": strokes,
                           "finished": sum(r.finished for r in results),
                           "mean_session_s": round(sum(r.seconds for r in results) / len(results), 2)}))


def _local_simulation_token(study_name: str) -> str:
    """The study's simulation token from the server's key on this machine (never making a
    key: a new one would be no server's)."""
    from app.config import Settings

    settings = Settings()
    if not settings.secret_key and not (settings.data_dir / "secret_key").exists():
        raise click.ClickException(
            "no simulation token: pass --token (the study's page on the dashboard shows it), "
            "or run this where the server's LEGIBLE_SECRET_KEY or LEGIBLE_DATA_DIR is set")
    return settings.simulation_token(study_name)


def _agreements(table, observers: tuple[str, ...], strokes, clips, delay, beta, threshold,
                predictor) -> list:
    """--agree-with: people's strokes against each observer on the clips they watched."""
    from study.analysis import tidy
    from study.analysis.agreement import agreement
    from study.analysis.manifest import load_clips

    if strokes is None or clips is None:
        raise click.UsageError("--agree-with compares people's strokes with the observers: "
                               "give --strokes (an export's strokes.csv, with its "
                               "--responses or alone) and --clips")
    config = ObserverConfig(reaction_delay_s=delay, beta=beta, threshold=threshold,
                            predictor=predictor)
    tracks, people = load_clips(clips), tidy.read_strokes(strokes)
    try:
        return [agreement(people, table, tracks, o, config) for o in observers]
    except (ValueError, KeyError) as exc:
        raise click.ClickException(f"--agree-with: {exc}") from exc


def _from_database(db_url: str, study_name: str, clips: str | None):
    """(responses, likert) of a study, through the same mapping as `legible export`."""
    from pathlib import Path

    from app.config import get_settings
    from app.services.exports import Exporter, study_named

    with database_session(db_url) as session:
        exporter = Exporter(session, study_named(session, study_name),
                            Path(clips or get_settings().clips_dir))
        responses, likert = exporter.frame("responses"), exporter.frame("likert")
    return responses, (likert if len(likert) else None)


@main.command()
@click.option("--export", "export_dir", type=click.Path(file_okay=False, exists=True),
              help="A study's export folder (`legible export`): its strokes.csv, points.csv "
                   "and responses.csv.")
@click.option("--db", "db_url", help="Or the study database (with --study).")
@click.option("--study", "study_name", help="Study name in the database.")
@click.option("--paper", "paper", is_flag=True,
              help="Or fit to the paper's published Table II (study/paper.json) instead of "
                   "people's strokes: the observer whose bots would give its figures on "
                   "--clips.")
@click.option("--clips", required=True, type=click.Path(exists=True, file_okay=False),
              help="The clip set the people watched (or to simulate the paper on); a "
                   "tracks-only manifest (`legible evaluate --tracks`) is enough.")
@click.option("--out", required=True, type=click.Path(dir_okay=False),
              help="The observer file to write (JSON); a plot of the fit goes beside it.")
@click.option("--bootstrap", default=CALIBRATION.bootstrap, show_default=True,
              help="Participant bootstrap resamples for the intervals.")
@click.option("--level", default=CALIBRATION.level, show_default=True,
              help="The intervals' level.")
@click.option("--seed", default=CALIBRATION.seed, show_default=True)
@click.option("--observer", type=click.Choice(CALIBRATED_OBSERVERS), default="bayes",
              show_default=True,
              help="The observer to fit: bayes (β, threshold) or seq2seq (its confidence "
                   "in a predictor's forecast: scale and threshold; needs --predictor).")
@click.option("--predictor", type=click.Path(exists=True),
              help="seq2seq: a training run (its latest predictor) or a predictor.pt.")
def calibrate(export_dir, db_url, study_name, paper, clips, out, bootstrap, level, seed,
              observer, predictor) -> None:
    """Fit the Bayes observer (β, commit threshold), or the seq2seq observer (the scale and
    threshold of its confidence in the forecast), and a person's scatter around it
    (reaction delay and its SD, lapses, aim in px) to people's guesses, with intervals.

    The observer file plays the fitted person anywhere an observer is named:
    `--observer calibrated:FILE` in simulate, analyze, power and reproduce.
    """
    from pathlib import Path

    from study.analysis.calibration import CalibrationError
    from study.analysis.manifest import ManifestError, load_clips

    if sum([export_dir is not None, db_url is not None, paper]) != 1:
        raise click.UsageError("give exactly one of --export, --db (with --study), --paper")
    if (observer == "seq2seq") != (predictor is not None):
        raise click.UsageError("--predictor goes with --observer seq2seq, which needs it")
    try:
        config = CalibrationConfig(bootstrap=bootstrap, level=level, seed=seed)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from exc
    try:
        tracks = load_clips(clips)
        if paper:
            from study.analysis.paper_fit import fit_paper

            fitted = fit_paper(tracks, config, observer, predictor)
        else:
            fitted = _calibrate_people(export_dir, db_url, study_name, clips, tracks, config,
                                       observer, predictor)
    except (CalibrationError, ManifestError, LookupError) as exc:
        raise click.ClickException(str(exc)) from exc
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(fitted.model.to_json(), indent=1) + "\n", encoding="utf-8")
    figure = fitted.plot(target.with_suffix(".png"))
    for line in fitted.summary_lines():
        click.echo(line)
    click.echo(f"wrote {target} and {figure}; use it as --observer calibrated:{target}")


def _calibrate_people(export_dir, db_url, study_name, clips, tracks, config, observer,
                      predictor):
    """`legible calibrate` on people: the export's (or the database's) strokes, points and
    exclusions."""
    from pathlib import Path

    from study.analysis import tidy
    from study.analysis.agreement import NOT_ANSWERS
    from study.analysis.calibration import calibrate as fit

    if db_url:
        if not study_name:
            raise click.UsageError("--db needs --study NAME")
        from app.services.exports import Exporter, study_named

        with database_session(db_url) as session:
            exporter = Exporter(session, study_named(session, study_name), Path(clips))
            strokes, points, responses = (exporter.frame(k) for k in
                                          ("strokes", "points", "responses"))
        source = f"study {study_name}"
    else:
        folder = Path(export_dir)
        try:
            strokes = tidy.read_strokes(folder / "strokes.csv")
            responses = tidy.read_responses(folder / "responses.csv")
            points = (tidy.read_csv(folder / "points.csv", POINT_COLUMNS)
                      if (folder / "points.csv").is_file() else None)
        except tidy.TidyError as exc:
            raise click.ClickException(str(exc)) from exc
        source = str(folder)
    left_out = {(str(r.participant), str(r.clip)) for r in responses.itertuples(index=False)
                if r.exclusion_reason in NOT_ANSWERS}
    return fit(strokes, tracks, config, points, left_out, source, observer, predictor)
