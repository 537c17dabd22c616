"""`legible reproduce`: the paper's Section V in one command, our figures beside its own.

Stages, each resuming from what is on disk in the output folder (so Ctrl-C is safe and a
rerun continues):

1. policies: the bundled ones, or (--train --seeds K) a sweep of the three methods × K
   training seeds by the bundled recipe (`legible sweep` into DIR/sweep/, on a local Ray),
   each method's median seed copied to DIR/runs/ (the sweep's bundling rule), so a
   replication that retrains reports its spread across seeds, not one draw;
2. evaluate: `legible evaluate` on --episodes random motions per method (DIR/evaluation/);
3. clips: the study set and a practice set, rendered as `legible render` does (DIR/clips/);
4. study: a fresh database (SQLite DIR/study.db unless --db), one study per observer with
   the paper's protocol (5 clips per category per block when the set allows);
5. bots: the real server (`app.serving.child_server`, a subprocess on a free loopback port) and
   --participants bots per observer through HTTP; a bot rerun resumes its session;
6. analysis: the export and `legible analyze` per observer (DIR/analysis/OBSERVER/), the
   power table, Fig. 6 (one scenario per category) and Fig. 7 (each policy's curves);
7. report: DIR/report.md, report.html, comparison.csv (always rewritten, from disk only).

It orchestrates training/, app/ and study/, so it lives in the command-line layer.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from contracts import methods as registry
from contracts.names import CATEGORIES
from legible.policies import (
    BUNDLED,
    BUNDLED_RECIPE,
    method_recipe,
    missing,
    policy_sources,
    trained_defaults,
)
from legible.reproduce_report import (
    EVALUATION_SEED,
    STAGES,
    analysed,
    draw_figures,
    write_report,
)
from study.config import (
    CALIBRATED_PREFIX,
    BotConfig,
    PowerConfig,
    observer_label,
    read_calibrated,
)
from training.config import RenderConfig

PRACTICE_SEED_OFFSET = 1000


def _evaluate(source, episodes: int, position: int, progress: bool) -> dict:
    """`legible evaluate` of one method's source without writing into its run (a worker
    process's job)."""
    from training.evaluate import evaluate
    from training.sources import source_env

    agent = source.make_controller()
    summary, _ = evaluate(agent, source_env(agent), episodes, EVALUATION_SEED, progress,
                          label=f"evaluate {source.method}", position=position)
    return summary


class ReproduceError(RuntimeError):
    """A stage cannot go on; the message says what to change."""


@dataclass(frozen=True)
class ReproduceConfig:
    out: Path
    train: bool = False
    #: The methods compared (trained policies; the registry's defaults unless named).
    methods: tuple[str, ...] = field(default_factory=trained_defaults)
    per_category: int = 30
    #: Training seeds per method with --train (1, 2, ..., seeds).
    seeds: int = 1
    participants: int = 15
    observers: tuple[str, ...] = ("bayes", "nearest", "seq2seq")
    episodes: int = 8000
    db_url: str | None = None
    seed: int | None = None
    #: Processes for evaluation and rendering (default: every CPU).
    workers: int = field(default_factory=lambda: max(1, os.cpu_count() or 1))
    #: How the bots behave (`legible simulate`'s options); each study gets its observer,
    #: the run's predictor and the clip seed on top.
    bots: BotConfig = field(default_factory=BotConfig)
    #: Resampled studies per participant count in the power section.
    power_simulations: int = PowerConfig.simulations
    #: How the clips are rendered (`--draft`: training.config.DRAFT_RENDER).
    render: RenderConfig = field(default_factory=RenderConfig)
    progress: bool = True

    def __post_init__(self) -> None:
        if registry.CONTROL not in self.methods:
            raise ReproduceError(f"--methods must include {registry.CONTROL}, the reference")
        for method in self.methods:
            registry.get(method)  # an unknown name is refused, with the known ones
        if self.per_category < len(self.methods):
            raise ReproduceError(f"--per-category must be at least {len(self.methods)}: a session "
                                 "shows no scene twice, so each block needs scenes of its own")
        if self.participants < 1 or self.episodes < 1 or self.seeds < 1:
            raise ReproduceError("--participants, --episodes and --seeds must be positive")

    @property
    def clips_per_category(self) -> int:
        """Clips per category in a block: the paper's 5, fewer where the set is smaller."""
        return min(5, self.per_category // len(self.methods))


class Reproduction:
    """One output folder and its stages."""

    def __init__(self, config: ReproduceConfig):
        self.config = config
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.state_path = self.out / "reproduce.json"
        self.state = json.loads(self.state_path.read_text()) if self.state_path.exists() else {}

    # -- bookkeeping ---------------------------------------------------------------------
    def _save(self) -> None:
        tmp = self.state_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.state, indent=1, sort_keys=True))
        tmp.replace(self.state_path)

    @contextmanager
    def _stage(self, name: str) -> Iterator[None]:
        began = time.perf_counter()
        if self.config.progress:
            tqdm.write(f"== {name}")
        yield
        # the time of the run that completed the stage; a rerun that finds it done keeps it
        # (so the report, which shows it, regenerates byte for byte)
        self.state.setdefault("stage_seconds", {}).setdefault(
            name, round(time.perf_counter() - began, 1))
        self._save()

    @property
    def runs(self) -> Path:
        return self.out / "runs" if self.config.train else BUNDLED

    @property
    def sweep(self) -> Path:
        """The --train sweep's folder (legible/sweep.py)."""
        return self.out / "sweep"

    @property
    def clips(self) -> Path:
        return self.out / "clips"

    @property
    def db_url(self) -> str:
        return self.config.db_url or f"sqlite:///{(self.out / 'study.db').resolve()}"

    def seed(self) -> int:
        """The clip set's seed: given, else the one recorded, else drawn and recorded."""
        if self.config.seed is not None:
            seed = self.config.seed
        else:
            from training.scenarios import study_seed

            seed = self.state.get("seed", study_seed())
        if self.state.get("seed", seed) != seed:
            raise ReproduceError(f"{self.out} holds a run with --seed {self.state['seed']}; "
                                 "give that seed or another --out")
        self.state["seed"] = seed
        self._save()
        return seed

    # -- stages ----------------------------------------------------------------------------
    def run_all(self) -> dict[str, Path]:
        seed = self.seed()
        steps = {"policies": self.policies, "evaluate": self.evaluate,
                 "clips": lambda: self.render(seed), "study": self.create_studies,
                 "bots": self.bots, "analysis": self.analysis}
        for name in STAGES:
            with self._stage(name):
                steps[name]()
            if name == "policies":
                self.check_policies()
        return write_report(self)

    @property
    def trained(self) -> tuple[str, ...]:
        """The methods that are trained policies (a planner has no run to train or load)."""
        return tuple(m for m in self.config.methods if registry.get(m).trained)

    def sources(self) -> list:
        """Every method's clip source: a trained one's run in runs/, a planner's own."""
        return policy_sources(self.runs, self.config.methods)

    def check_policies(self) -> None:
        """Every later stage rests on the policies: a folder made with others is refused
        (its evaluations, clips and bots would silently mix two sets). A planner's
        identity names its settings."""
        runs = {s.method: s.identity for s in self.sources()}
        if self.state.setdefault("policies", runs) != runs:
            raise ReproduceError(f"{self.out} was made with other policies than "
                                 f"{self.runs}; reproduce into another --out")
        self._save()

    def policies(self) -> None:
        if not self.config.train:
            absent = [m for m in missing(BUNDLED) if m in self.trained]
            if absent:
                raise ReproduceError(f"no bundled policy for {', '.join(absent)} in {BUNDLED};"
                                     " retrain with --train")
            return
        from legible.sweep import SweepSpec, run_sweep
        from legible.sweep_report import bundle, write_report

        spec = SweepSpec(methods=self.trained,
                         seeds=tuple(range(1, self.config.seeds + 1)),
                         recipe=dict(BUNDLED_RECIPE),
                         method_recipe=method_recipe(self.trained),
                         episodes=max(1, self.config.episodes // 2),
                         per_category=self.config.per_category)
        errors = run_sweep(self.sweep, spec, max_cpus=self.config.workers,
                           echo=(lambda text: tqdm.write(text)) if self.config.progress
                           else (lambda text: None))
        if errors:
            raise ReproduceError("training failed: " + "; ".join(f"{k}: {v}"
                                                                  for k, v in errors.items()))
        write_report(self.sweep)
        bundle(self.sweep, self.runs)

    def policies_fact(self) -> str:
        """Where the policies came from; for a retraining, its seeds and spread."""
        if not self.config.train:
            return "bundled"
        summary = json.loads((self.sweep / "summary.json").read_text())
        chosen = ", ".join(f"{m} seed {s}" for m, s in summary["median_seeds"].items())
        spread = "; ".join(
            f"{r['method']} {r['mean_diff']:+.3f} [{r['mean_low']:+.3f}, {r['mean_high']:+.3f}]"
            for r in summary.get("across_seeds", []) if r["measure"] == "trajectory_ratio")
        return (f"retrained, {self.config.seeds} seed(s) per method (sweep/report.md); median "
                f"seeds {chosen}" + (f"; trajectory ratio − FastApp across seeds, mean [95 % "
                                     f"CI]: {spread}" if spread else ""))

    def evaluate(self) -> None:
        """Every method at once, one process each (as many as --workers allow)."""
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        folder = self.out / "evaluation"
        folder.mkdir(exist_ok=True)
        want = {"episodes": self.config.episodes, "seed": EVALUATION_SEED}
        def done(path: Path) -> bool:
            stored = json.loads(path.read_text()) if path.exists() else {}
            return all(stored.get(k) == v for k, v in want.items())

        todo = [m for m in self.config.methods if not done(folder / f"{m}.json")]
        if not todo:
            return
        sources = {s.method: s for s in self.sources()}
        with ProcessPoolExecutor(min(len(todo), self.config.workers),
                                 mp_context=multiprocessing.get_context("spawn")) as pool:
            jobs = {m: pool.submit(_evaluate, sources[m], self.config.episodes, k,
                                   self.config.progress) for k, m in enumerate(todo)}
            for method, job in jobs.items():
                (folder / f"{method}.json").write_text(
                    json.dumps({**want, "method": method, **job.result()}, indent=1))

    def render(self, seed: int) -> None:
        from training.clips import build_clip_set, build_practice_set

        bar = tqdm if self.config.progress else None
        build_clip_set(self.sources(),
                       "study", self.clips, per_category=self.config.per_category, seed=seed,
                       render=self.config.render, workers=self.config.workers, progress=bar)
        build_practice_set(self.clips, seed + PRACTICE_SEED_OFFSET, render=self.config.render,
                           progress=bar)

    def study_name(self, observer: str) -> str:
        return f"reproduce-{observer}"

    @property
    def observers(self) -> dict[str, str]:
        """Each observer's name in folders, studies and the report, with what the option
        gave (a calibrated one's name is `calibrated-STEM`; study/config.py)."""
        return {observer_label(o): o for o in self.config.observers}

    def _bots_of(self, spec: str) -> BotConfig:
        """The bots of one observer: the options' (--delay, the noise options), or a
        calibrated observer's fitted parameters and person."""
        bots = dataclasses.replace(self.config.bots, seed=self.state["seed"])
        if spec.startswith(CALIBRATED_PREFIX):
            return read_calibrated(spec).bots(bots)
        return dataclasses.replace(
            bots, observers=(spec,),
            observer_config=dataclasses.replace(bots.observer_config,
                                                predictor=str(self._predictor_run())))

    def create_studies(self) -> None:
        from sqlalchemy import select

        from app.db import session_factory, upgrade
        from app.models import Study
        from app.services.studies import StudyError, create_study
        from study.protocol import StudyConfig

        upgrade(self.db_url)
        with session_factory(self.db_url)() as session:
            for observer in self.observers:
                name = self.study_name(observer)
                if session.scalar(select(Study).where(Study.name == name)) is not None:
                    continue
                config = StudyConfig.model_validate({
                    "name": name, "title": f"Reproduction ({observer} bots)",
                    "clip_sets": ["study"], "practice_set": "practice", "practice_clips": 1,
                    "clips_per_category": self.config.clips_per_category,
                    "methods": list(self.config.methods), "target_participants": self.config.participants,
                    # bots do not wait out the clips; their views are kept and flagged
                    "fast_completion": "flag"})
                try:
                    create_study(session, config, self.clips)
                except StudyError as exc:
                    raise ReproduceError(str(exc)) from exc
            session.commit()

    def _predictor_run(self) -> Path:
        """The run whose motion predictor the seq2seq observer uses: that of a method whose
        reward reads the forecast (TrajDist), which trained it hardest; else the first's."""
        reads = [m for m in self.trained if registry.get(m).needs_predictions]
        return self.runs / (reads or list(self.trained))[0]

    def bots(self) -> None:
        import asyncio

        from app.config import Settings
        from study.bots import SimulationError, simulate

        todo = [o for o in self.observers if not (self.out / "bots" / f"{o}.json").exists()]
        if not todo:
            return
        (self.out / "bots").mkdir(exist_ok=True)
        with self.server() as url:
            settings = Settings(data_dir=self.out / "server")  # the server's key, once started
            for observer in todo:
                cfg = self._bots_of(self.observers[observer])
                with tqdm(total=self.config.participants, unit="bot", desc=f"{observer} bots",
                          disable=not self.config.progress) as bar:
                    try:
                        # one bot at a time: the sessions are planned in the same order on
                        # every run, whatever the machine's speed
                        name = self.study_name(observer)
                        results = asyncio.run(simulate(url, name, self.config.participants,
                                                       self.clips, cfg,
                                                       settings.simulation_token(name),
                                                       concurrency=1, prefix=observer,
                                                       progress=bar))
                    except SimulationError as exc:
                        raise ReproduceError(str(exc)) from exc
                (self.out / "bots" / f"{observer}.json").write_text(
                    json.dumps([asdict(r) | {"seconds": round(r.seconds, 2)} for r in results],
                               indent=1))

    @contextmanager
    def server(self) -> Iterator[str]:
        """The study server on a free loopback port for the length of the block."""
        from app.serving import ServerDidNotStart, child_server

        env = {"LEGIBLE_DATABASE_URL": self.db_url, "LEGIBLE_CLIPS_DIR": str(self.clips),
               "LEGIBLE_DATA_DIR": str(self.out / "server"),
               # every bot comes from this machine's address
               "LEGIBLE_ENROL_MAX_PER_CLIENT": "0"}
        with open(self.out / "server.log", "a") as log:
            try:
                with child_server(env, log=log) as url:
                    yield url
            except ServerDidNotStart as exc:
                raise ReproduceError(f"{exc}: see {log.name}") from exc

    def analysis(self) -> None:
        from app.db import session_factory
        from app.services.exports import Exporter, study_named
        from study.analysis.power import power_table
        from study.analysis.report import write_report
        from study.config import PowerConfig

        for observer in self.observers:
            folder = self.out / "analysis" / observer
            if (folder / "power.csv").exists():
                continue
            with session_factory(self.db_url)() as session:
                exporter = Exporter(session, study_named(session, self.study_name(observer)),
                                    self.clips)
                exporter.write(folder / "export")
            result = analysed(folder / "export")
            write_report(result, folder, f"Reproduction: {observer} bots")
            power_table(result.observations, result.methods,
                        PowerConfig(simulations=self.config.power_simulations,
                                    clips_per_method=len(CATEGORIES) * self.config.clips_per_category)
                        ).to_csv(folder / "power.csv", index=False)
        draw_figures(self)
