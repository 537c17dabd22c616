"""What a clip set is made from: sources (a method's controller and its identity) and the
selection of their scenarios (paper §IV-A), shared by rendering (training/clips.py), the
tracks-only sets (`legible evaluate --tracks`) and the analysis of motions without video."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial

from contracts.manifest import Skipped
from training.config import CATEGORIES, EnvConfig, RenderConfig, ScriptedConfig
from training.recording import Controller, Episode, record
from training.scenarios import scenario


class SelectionError(RuntimeError):
    """A method that cannot fill a category of the clip set within the tries."""


@dataclass(frozen=True)
class Source:
    """A method to render: its name in the manifest, an identity for the clip hash, and a
    factory for its controller (called once per selection batch)."""

    method: str
    identity: str
    make_controller: Callable[[], Controller]


def scripted_source(method: str = "scripted", seed: int = 0,
                    config: ScriptedConfig | None = None) -> Source:
    """The scripted reach as a clip source. Its identity names the planner's seed and
    settings, so a change to either renders the clips again (a run's identity is in
    training/run_dir.py)."""
    from training.controllers import ScriptedController

    config = config or ScriptedConfig()
    settings = json.dumps(dataclasses.asdict(config), sort_keys=True)
    digest = hashlib.sha256(settings.encode()).hexdigest()[:12]
    return Source(method, f"controller:scripted:{seed}:{digest}",
                  partial(ScriptedController, config, seed))


def source_env(controller: Controller) -> EnvConfig:
    """The env a source's controller runs in: a trained policy's own (its run's config),
    the default scene's for a scripted or planned one."""
    config = getattr(controller, "config", None)
    return config if isinstance(config, EnvConfig) else EnvConfig()


def clip_id(source: Source, sc_key: str, env: EnvConfig, render: RenderConfig) -> str:
    """A clip's id: a hash of every input, the method it is shown as included (one
    controller may stand for two methods, e.g. the scripted reach in a test study)."""
    text = json.dumps([source.method, source.identity, sc_key, env.config_hash(),
                       render.identity()])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def select(source: Source, env: EnvConfig, seed: int, per_category: int,
           categories: Iterable[str] = CATEGORIES, chunk: int | None = None,
           max_tries: int = 20) -> tuple[list[Episode], list[Skipped]]:
    """The first `per_category` successful episodes per category, and the skipped ones."""
    chosen: list[Episode] = []
    skipped: list[Skipped] = []
    for category in categories:
        found: list[Episode] = []
        start = 0
        size = chunk or max(4, int(per_category * 1.3))
        for _ in range(max_tries):
            scs = [scenario(seed, category, i, env) for i in range(start, start + size)]
            for ep in record(scs, source.make_controller(), env):
                if len(found) == per_category:
                    break
                if ep.outcome == "success":
                    found.append(ep)
                else:
                    skipped.append(Skipped(method=source.method, category=category,
                                           scenario_seed=seed,
                                           scenario_index=ep.scenario.index,
                                           reason=ep.outcome))
            start += size
            if len(found) == per_category:
                break
        else:
            raise SelectionError(f"{source.method} succeeded on only {len(found)} of "
                               f"{start} {category} scenarios; wanted {per_category}")
        chosen.extend(found)
    return chosen, skipped
