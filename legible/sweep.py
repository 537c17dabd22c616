"""`legible sweep`: methods × training seeds on Ray, each run evaluated and measured.

A sweep folder::

    sweep.json                 the SweepSpec (methods, seeds, recipe, measurement settings);
                               a rerun with another spec is refused
    runs/<method>-s<seed>/     one trial: a run directory written by `legible train`'s own
                               code (training.joint.train), plus
        sweep-evaluation.json  success / collisions / timeouts on `episodes` random
                               scenarios of each evaluation seed, and pooled
        tracks.json            the study test set as a tracks-only clip manifest
        legibility.csv         per clip: Bayes trajectory / time ratio, path ratio, Dragan's L
        first-iteration.json   where its iteration 1 came from, if another trial trained it
        trial.json             written last: the trial is done
    shared/first-iteration-<key>/  iteration 1 of trials that train the same one (below),
                               removed once they are all done
    baseline/                  the scripted reach's tracks and legibility (no training)
    driver-time.json           the driver's wall time, one segment per run that had work
                               (a sweep resumed after Ctrl-C or a killed session adds one)
    summary.json, trials.csv, report.md, report.html, figures/   (legible/sweep_report.py)

A trial is one Ray task with `cpus_per_trial` CPUs (torch's threads set to them inside it).
Every stage of a trial resumes from its files, and training resumes per iteration, so a
rerun after Ctrl-C or a killed driver finishes what is missing and retrains nothing that
is done. A file lock per trial keeps a worker left over from a killed driver and a new one
from writing the same run.

Iteration 1 of every run trains with FastApp (Algorithm 1), so trials of one seed whose
configs differ only in the reward (FastApp and EffDist with the bundled recipe) train the
same iteration 1, bit for bit. The sweep trains it once: the trial that trains it
(`first_iteration_donors`) copies its checkpoint to shared/ as soon as it is written, and
the others start from that copy, resuming as from their own checkpoint (one iteration in
13 of the bundled sweep's). Trials are handed to Ray longest first (`schedule`), so that
no long trial is left to run alone at the end, and a trial that takes iteration 1 from
another is held back until that iteration is there.

It joins training/, study/ and Ray, so it lives in the command-line layer.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from legible.policies import BUNDLED_RECIPE, method_recipe, trained_defaults
from legible.sweep_progress import (
    DriverClock,
    LiveTable,
    status_rows,
    trial_name,
    trial_status,
    write_json,
)

SPEC_FILE = "sweep.json"
#: The study test set's seed: no choice of this project was made on it (the
#: results page's other test sets are 2027 and 4242; design checks used 11 and 777).
TEST_SEED = 5150
#: Evaluation seeds of the random scenarios (two, so a rate rests on two samples).
EVAL_SEEDS = (101, 102)
BASELINE = "scripted"


class SweepError(ValueError):
    """A sweep folder or spec that cannot be used as asked (the message says why)."""


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep trains and how it measures; stored as sweep.json."""

    methods: tuple[str, ...] = field(default_factory=trained_defaults)
    seeds: tuple[int, ...] = (1, 2, 3, 4, 5)
    #: Training options shared by every method and each method's own (TRAIN_OPTIONS names).
    recipe: dict[str, Any] = field(default_factory=lambda: dict(BUNDLED_RECIPE))
    #: Defaults to the recipes of the trained default methods (contracts/methods.py).
    method_recipe: dict[str, dict[str, Any]] = field(default_factory=method_recipe)
    episodes: int = 1000
    eval_seeds: tuple[int, ...] = EVAL_SEEDS
    test_seed: int = TEST_SEED
    per_category: int = 30

    def options(self, method: str, seed: int) -> dict[str, Any]:
        """The `legible train` options of one trial."""
        return {**self.recipe, **self.method_recipe.get(method, {}), "reward": method,
                "seed": seed}

    def trials(self) -> list[tuple[str, int]]:
        """Every (method, seed), seed by seed (the order of tables and reports)."""
        return [(m, s) for s in self.seeds for m in self.methods]

    def first_iteration_donors(self) -> dict[tuple[str, int], tuple[str, int]]:
        """Each trial that takes its iteration 1 from another → that trial: of the trials
        with one `first_iteration_key`, the one with the most iterations (the first in
        `trials()` order among equals) trains it."""
        from training.run_dir import first_iteration_key
        from training.train_config import train_config

        configs = {t: train_config(self.options(*t)) for t in self.trials()}
        groups: dict[str, list[tuple[str, int]]] = {}
        for t, config in configs.items():
            groups.setdefault(first_iteration_key(config), []).append(t)
        out = {}
        for members in groups.values():
            donor = max(members, key=lambda t: configs[t].iterations)  # max keeps the first
            out.update({t: donor for t in members if t != donor})
        return out

    def schedule(self) -> list[tuple[str, int]]:
        """The order trials are handed to Ray: the most iterations to train first (a long
        trial started last would run alone at the end, one core idle), `trials()` order
        among equals. A trial that takes iteration 1 from another trains one iteration
        fewer than it, so it comes after it."""
        from training.train_config import train_config

        donors = self.first_iteration_donors()
        trained = {t: train_config(self.options(*t)).iterations - (t in donors)
                   for t in self.trials()}
        return sorted(self.trials(), key=lambda t: -trained[t])

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> SweepSpec:
        known = {f.name for f in dataclasses.fields(cls)}
        data = {k: v for k, v in data.items() if k in known}  # a field added since: default
        for key in ("methods", "seeds", "eval_seeds"):
            data[key] = tuple(data[key])
        return cls(**data)


def shared_first_iteration(folder: Path, spec: SweepSpec, method: str, seed: int) -> Path:
    """Where the trials that train one iteration 1 share it."""
    from training.run_dir import first_iteration_key
    from training.train_config import train_config

    key = first_iteration_key(train_config(spec.options(method, seed)))
    return folder / "shared" / f"first-iteration-{key}"


def open_sweep(folder: Path, spec: SweepSpec) -> SweepSpec:
    """Create the sweep folder with its spec, or check that it holds the same spec."""
    from training.train_config import train_config

    for method, seed in spec.trials():  # a typo in a recipe fails here, before Ray starts
        train_config(spec.options(method, seed))
    path = folder / SPEC_FILE
    if path.exists():
        stored = SweepSpec.from_json(json.loads(path.read_text()))
        if stored != spec:
            differ = [k for k in spec.to_json() if spec.to_json()[k] != stored.to_json()[k]]
            raise SweepError(f"{folder} holds a sweep with other settings ({', '.join(differ)});"
                             " rerun it with the same options or choose another --out")
        return stored
    folder.mkdir(parents=True, exist_ok=True)
    write_json(path, spec.to_json())
    return spec


# -- one trial (runs in a Ray worker) ----------------------------------------------------------
def _measure(sources: list, out: Path, spec: SweepSpec) -> None:
    """tracks.json and legibility.csv of `sources` on the study test set."""
    from study.analysis.legibility import observer_measures
    from study.analysis.manifest import track
    from study.config import ObserverConfig
    from training.clips import build_track_set

    tracks_file = out / "tracks.json"
    if not tracks_file.exists():
        build_track_set(sources, tracks_file, spec.per_category, spec.test_seed)
    legibility = out / "legibility.csv"
    if not legibility.exists():
        from contracts.manifest import Manifest

        manifest = Manifest.read(tracks_file)
        df = observer_measures([track(c) for c in manifest.clips], "bayes",
                               ObserverConfig(reaction_delay_s=0.0))
        tmp = legibility.with_name(legibility.name + ".tmp")
        df.to_csv(tmp, index=False)
        os.replace(tmp, legibility)


def run_trial(folder: str, method: str, seed: int, threads: int = 1,
              extra_methods: tuple = ()) -> dict:
    """Train (or finish training) one run, evaluate it and measure its legibility; every
    stage resumes from its files. Returns trial.json's content. `extra_methods` are the
    methods the driver registered at run time (a worker process has only the built-in ones
    and those of installed packages)."""
    import torch
    from filelock import FileLock

    from contracts import methods as registry
    from training.evaluate import evaluate
    from training.joint import train
    from training.policy import TrainedPolicy, run_source
    from training.run_dir import (
        CONFIG_FILE,
        checkpoints,
        copy_first_iteration,
        keep_final_checkpoint,
        latest_checkpoint,
        read_config,
        read_state,
        start_run,
    )
    from training.train_config import train_config

    registry.adopt(extra_methods)
    torch.set_num_threads(threads)
    root = Path(folder)
    spec = SweepSpec.from_json(json.loads((root / SPEC_FILE).read_text()))
    run = root / "runs" / trial_name(method, seed)
    run.mkdir(parents=True, exist_ok=True)
    with FileLock(str(run / ".lock")):
        done = run / "trial.json"
        if done.exists():
            return json.loads(done.read_text())
        started = time.time()
        resumed = (run / CONFIG_FILE).exists()
        donors = spec.first_iteration_donors()
        shared = shared_first_iteration(root, spec, method, seed)
        if not resumed:
            start_run(train_config(spec.options(method, seed)), run)
        donor = donors.get((method, seed))
        if donor is not None and not checkpoints(run) and shared.exists():
            write_json(run / "first-iteration.json", {"from": trial_name(*donor)})
            copy_first_iteration(shared, run)

        def share(iteration: int) -> None:
            if iteration == 1 and (method, seed) in donors.values() and not shared.exists():
                copy_first_iteration(run, shared)

        if any(c.iteration == 1 for c in checkpoints(run)):
            share(1)  # a donor stopped between its checkpoint and the copy
        train(run, progress=False, threads=threads, after_iteration=share)
        trained = time.time()
        evaluation = run / "sweep-evaluation.json"
        if not evaluation.exists():
            policy = TrainedPolicy(run)
            per_seed = {str(s): evaluate(policy, policy.config, spec.episodes, s)[0]
                        for s in spec.eval_seeds}
            write_json(evaluation, {"per_seed": per_seed, "pooled": _pooled(per_seed)})
        _measure([run_source(run, method)], run, spec)
        keep_final_checkpoint(run)  # what re-measuring needs, not every iteration
        config = read_config(run)
        state = read_state(latest_checkpoint(run))
        # the training time over every session (checkpoints record it); a run resumed from
        # checkpoints older than that record has only this session's, marked as partial
        whole = "train_s" in state or not resumed
        first = run / "first-iteration.json"
        result = {"method": method, "seed": seed, "iterations": config.iterations,
                  "first_iteration_from": (json.loads(first.read_text())["from"]
                                           if first.exists() else None),
                  "env_steps": state["env_steps"],
                  "train_wall_s": state.get("train_s", round(trained - started, 1)),
                  "train_time_partial": not whole,
                  "wall_s": round(time.time() - started, 1), "threads": threads}
        write_json(done, result)
        return result


def _pooled(per_seed: dict[str, dict]) -> dict:
    """Rates over all evaluation seeds together (their episodes added up)."""
    n = sum(s["episodes"] for s in per_seed.values())
    out: dict[str, float | int] = {"episodes": n}
    for key in ("success_rate", "collision_rate", "timeout_rate"):
        out[key] = sum(s[key] * s["episodes"] for s in per_seed.values()) / n
    return out


def run_baseline(folder: str) -> None:
    """The scripted reach on the study test set (what FastApp is held against)."""
    from training.sources import scripted_source

    root = Path(folder)
    spec = SweepSpec.from_json(json.loads((root / SPEC_FILE).read_text()))
    out = root / "baseline"
    out.mkdir(exist_ok=True)
    _measure([scripted_source(BASELINE, seed=1)],
             out, spec)


# -- the driver -------------------------------------------------------------------------------
def run_sweep(folder: Path, spec: SweepSpec, address: str | None = None,
              cpus_per_trial: int = 1, max_cpus: int | None = None, poll_s: float = 5.0,
              echo: Callable[[str], None] | None = None) -> dict[str, str]:
    """Run every trial not yet done on Ray and the baseline; returns {trial: error} of the
    failed ones. A local Ray (with `max_cpus` CPUs, default all) is started unless
    `address` names a running cluster (`ray start --head` prints it)."""
    import ray

    from contracts import methods as registry

    echo = echo or (lambda text: print(text, file=sys.stderr, flush=True))
    spec = open_sweep(folder, spec)
    root = str(folder.resolve())
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address or "local", num_cpus=None if address else max_cpus,
                 include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    trial = ray.remote(run_trial)
    baseline = ray.remote(run_baseline)
    todo = [t for t in spec.schedule() if trial_status(folder, spec, *t).stage != "done"]
    donors = spec.first_iteration_donors()
    pending: dict[Any, str] = {}

    def submit(method: str, seed: int) -> None:
        ref = trial.options(num_cpus=cpus_per_trial, max_retries=0).remote(
            root, method, seed, cpus_per_trial, registry.extras())
        pending[ref] = trial_name(method, seed)

    def ready_to_start(t: tuple[str, int]) -> bool:
        """A trial that takes iteration 1 from another waits for it (or for that trial to
        end without it: then it trains its own)."""
        donor = donors.get(t)
        return (donor is None or shared_first_iteration(folder, spec, *t).exists()
                or trial_name(*donor) not in pending.values() and donor not in todo)

    errors: dict[str, str] = {}
    table = LiveTable(echo, sys.stderr.isatty())
    want_baseline = not (folder / "baseline" / "legibility.csv").exists()
    clock = (DriverClock(folder, ray.cluster_resources().get("CPU", 0.0))
             if todo or want_baseline else None)
    try:
        while todo or pending or want_baseline:
            for t in [t for t in todo if ready_to_start(t)]:
                todo.remove(t)
                submit(*t)
            if want_baseline:  # queued behind the first trials: it is short
                pending[baseline.options(num_cpus=1).remote(root)] = BASELINE
                want_baseline = False
            ready, _ = ray.wait(list(pending), timeout=poll_s) if pending else ([], [])
            for ref in ready:
                name = pending.pop(ref)
                try:
                    ray.get(ref)
                except Exception as exc:  # a failed trial must not stop the others
                    errors[name] = f"{type(exc).__name__}: {exc}"
                    echo(f"{name} failed: {errors[name]}")
            statuses = [trial_status(folder, spec, m, s) for m, s in spec.trials()]
            table.show(status_rows(statuses, errors))
            if clock is not None:
                clock.tick(sum(st.stage == "done" for st in statuses))
        if not errors:
            shutil.rmtree(folder / "shared", ignore_errors=True)  # every trial has its copy
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started_here:
            ray.shutdown()
    return errors
