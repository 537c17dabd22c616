"""The run directory: what a training run leaves on disk, and the one way to read it.

Training (training/joint.py) writes it, and inference (training/policy.py), the
observers (study/analysis/observers.py), the command line, the demo, reproduce and the sweep read it
through this module alone, so none of them imports the training loop.

A run directory::

    config.json                 the resolved TrainConfig: everything that shapes the
                                policy's motion (reward, ω, limits, the residual, the
                                scripted base's planner settings), digested by `run_digest`
    checkpoints/iter-NNNN/      policy.zip (SB3), normalizer.pkl (VecNormalize running
                                statistics), predictor.pt, state.json (the config's digest)
    metrics.csv                 one row per PPO update and one per predictor training
    training.png                the paper's Fig. 7 (predictor loss, task and legible reward)

A run as a clip source (`training.policy.run_source`) has one identity, `run:METHOD:ITERATION:DIGEST:WEIGHTS`
(WEIGHTS a hash of the checkpoint's files), wherever it comes from (the bundled policies, a
sweep, `legible render --run`): a retrained or edited run renders again, a moved or copied
one does not. The compatibility rule (`check_compatible`) refuses a run trained in another
scene or physics than the clips are rendered in, on every path.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import ValidationError

from contracts import methods
from training.config import EnvConfig
from training.train_config import TrainConfig

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv, VecNormalize

    from training.predictor import MotionPredictor

#: The run directory's layout (drawn in the module's docstring): every reader and writer,
#: here and elsewhere, builds its paths from these names.
CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
FIGURE_FILE = "training.png"
EVALUATION_FILE = "evaluation.json"
CHECKPOINTS_DIR = "checkpoints"
POLICY_FILE, NORMALIZER_FILE, PREDICTOR_FILE, STATE_FILE = (
    "policy.zip", "normalizer.pkl", "predictor.pt", "state.json")
#: The files of a checkpoint that make the policy act as it does.
WEIGHT_FILES = (POLICY_FILE, NORMALIZER_FILE, PREDICTOR_FILE)


def checkpoint_path(run: Path, iteration: int) -> Path:
    """Where iteration `iteration`'s checkpoint of `run` lies (whether or not it is there)."""
    return run / CHECKPOINTS_DIR / f"iter-{iteration:04d}"


class RunError(ValueError):
    """A run directory that cannot be used as asked (the message says why and what to do)."""


@dataclass(frozen=True)
class Checkpoint:
    path: Path
    iteration: int


def run_digest(run: Path) -> str:
    """The digest of a run's config.json as written; every checkpoint carries it. It is of
    the file, not of the config re-serialised by this version, so a field added since (with
    its default) does not orphan older runs, while an edit of the file is still caught."""
    data = json.loads((run / CONFIG_FILE).read_text())
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def start_run(config: TrainConfig, out: Path) -> None:
    """Create the run directory with its config.json; refuses to overwrite another run."""
    if (out / CONFIG_FILE).exists():
        raise RunError(f"{out} already holds a run; continue it with `legible train --resume "
                       f"--out {out}` or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    (out / CONFIG_FILE).write_text(json.dumps(config.to_dict(), indent=1))


def read_config(run: Path) -> TrainConfig:
    path = run / CONFIG_FILE
    if not path.exists():
        raise RunError(f"{run} is not a training run (no config.json); "
                       f"make one with `legible train --out {run}`")
    try:
        return TrainConfig.from_dict(json.loads(path.read_text()))
    except (json.JSONDecodeError, ValidationError, methods.MethodError) as exc:
        raise RunError(f"{path} is not a config this version of Legible can read (an older "
                       f"run's, edited by hand, or of a method not registered here): "
                       f"{exc}") from exc


def checkpoints(run: Path) -> list[Checkpoint]:
    root = run / CHECKPOINTS_DIR
    found = [Checkpoint(p, int(p.name.split("-")[1])) for p in root.glob("iter-*")
             if (p / STATE_FILE).exists()] if root.exists() else []
    return sorted(found, key=lambda c: c.iteration)


def latest_checkpoint(run: Path) -> Checkpoint:
    found = checkpoints(run)
    if not found:
        raise RunError(f"{run} has no checkpoint yet")
    return found[-1]


def read_state(ckpt: Checkpoint) -> dict:
    return json.loads((ckpt.path / STATE_FILE).read_text())


def check_checkpoint(ckpt: Checkpoint) -> dict:
    """Refuse a checkpoint written under another config than the run's config.json;
    returns its state."""
    state = read_state(ckpt)
    run = ckpt.path.parents[1]
    if state["config_digest"] != run_digest(run):
        raise RunError(f"checkpoint {ckpt.path} was written with a different config "
                       f"({state['config_digest']}) than {run}/config.json "
                       f"({run_digest(run)}); restore the config.json that made it")
    return state


def first_iteration_key(config: TrainConfig) -> str:
    """What a run's iteration 1 is a function of: its config as that iteration reads it
    (Algorithm 1 trains it with FastApp whatever the method: `TrainConfig.env_config`), less
    the number of iterations. Runs with one key train the same iteration 1, bit for bit on
    one machine (every generator is seeded from (seed, iteration)), so a sweep trains it
    once (`copy_first_iteration`; docs/architecture.md, "Training's hot path")."""
    first = dataclasses.replace(config, env=config.env_config(1), iterations=1)
    return hashlib.sha256(json.dumps(first.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


def copy_first_iteration(source: Path, dest: Path) -> None:
    """Put `source`'s iteration 1 (its checkpoint, and its metrics log) into `dest`, which
    then resumes from it as from its own. `dest` is a new run (config.json only) whose
    `first_iteration_key` is `source`'s, or a folder that is no run yet, which gets a copy
    of `source`'s config.json too (a sweep's shared copy). Written into a temporary folder
    and renamed into place, so a reader finds all of it or nothing."""
    config = read_config(source)
    ckpt = next((c for c in checkpoints(source) if c.iteration == 1), None)
    if ckpt is None:
        raise RunError(f"{source} has no checkpoint of iteration 1 to copy")
    if (dest / CONFIG_FILE).exists():
        if first_iteration_key(read_config(dest)) != first_iteration_key(config):
            raise RunError(f"{dest} would not train the iteration 1 of {source} (their "
                           "configs differ in more than the reward and the iterations)")
        if checkpoints(dest):
            raise RunError(f"{dest} has checkpoints already; it trains on from its own")
        _copy_iteration_one(source, ckpt, dest)
        return
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    shutil.copy2(source / CONFIG_FILE, tmp / CONFIG_FILE)
    _copy_iteration_one(source, ckpt, tmp)
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)


def _copy_iteration_one(source: Path, ckpt: Checkpoint, dest: Path) -> None:
    # The whole log: a training that resumes keeps only the rows of the iterations its
    # checkpoint holds (training/joint.py, _MetricsLog), as after a stop of its own.
    shutil.copy2(source / METRICS_FILE, dest / METRICS_FILE)
    final = dest / CHECKPOINTS_DIR / ckpt.path.name
    tmp = final.with_name(final.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(ckpt.path, tmp)
    state = read_state(ckpt)
    state["config_digest"] = run_digest(dest)  # the checkpoint is now of dest's config
    (tmp / STATE_FILE).write_text(json.dumps(state, indent=1))
    os.replace(tmp, final)


def keep_final_checkpoint(run: Path) -> None:
    """Drop what a finished run no longer needs (a sweep keeps dozens of runs): every
    checkpoint but the last, except the previous iteration's predictor, which the final
    policy acts through (training.policy.TrainedPolicy). The run can still be loaded,
    evaluated and measured, not resumed from an earlier iteration."""
    found = checkpoints(run)
    if len(found) < 2:
        return
    for ckpt in found[:-2]:
        shutil.rmtree(ckpt.path)
    for item in found[-2].path.iterdir():
        if item.name not in (PREDICTOR_FILE, STATE_FILE):
            item.unlink()


def new_predictor(config: TrainConfig) -> MotionPredictor:
    from training.predictor import MotionPredictor

    return MotionPredictor(config.predictor, config.predictor_training, seed=config.seed)


def load_predictor(ckpt: Checkpoint, config: TrainConfig) -> MotionPredictor:
    import torch

    predictor = new_predictor(config)
    try:
        predictor.load_state_dict(torch.load(ckpt.path / PREDICTOR_FILE, weights_only=True))
    except ValueError as exc:
        raise RunError(f"{ckpt.path}: {exc}") from exc
    return predictor


def load_normalizer(ckpt: Checkpoint, venv: VecEnv | None = None) -> VecNormalize:
    """The checkpoint's observation (and reward) normaliser, wrapping `venv` when given (the
    policy alone only needs its statistics)."""
    if venv is not None:
        from stable_baselines3.common.vec_env import VecNormalize

        return VecNormalize.load(str(ckpt.path / NORMALIZER_FILE), venv)
    with open(ckpt.path / NORMALIZER_FILE, "rb") as f:  # what VecNormalize.load reads
        return pickle.load(f)


# -- a run as a clip source ------------------------------------------------------------------
def weights_digest(ckpt: Checkpoint) -> str:
    """A hash of the checkpoint's weights (and of the previous iteration's predictor, which
    the policy acts through): what the config's digest cannot see, e.g. a run retrained
    under the same config by another version of the code."""
    h = hashlib.sha256()
    previous = checkpoint_path(ckpt.path.parent.parent, ckpt.iteration - 1) / PREDICTOR_FILE
    for path in [*(ckpt.path / name for name in WEIGHT_FILES), previous]:
        if path.exists():
            h.update(path.name.encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def run_identity(run: Path) -> str:
    """The run's identity as a clip source (see the module's docstring)."""
    config, ckpt = read_config(run), latest_checkpoint(run)
    return f"run:{config.reward}:{ckpt.iteration}:{run_digest(run)}:{weights_digest(ckpt)}"


def check_compatible(run: Path, env: EnvConfig | None = None) -> TrainConfig:
    """The compatibility rule: a run is rendered only in the scene, physics, limits and
    episode length it was trained in (`env`, default: the clips' default); the reward and
    ω may differ, as they do between methods. Returns the run's config."""
    config = read_config(run)
    if _world(config.env) != _world(env or EnvConfig()):
        raise RunError(f"{run} was trained in another scene/physics config than the clip "
                       "sets are rendered in")
    return config


def _world(env: EnvConfig) -> EnvConfig:
    """`env` without what differs between methods (the reward and its ω)."""
    return dataclasses.replace(env, reward=methods.CONTROL, omega=0.0)

