"""The run directory (training/run_dir.py): one identity for a run as a clip source, one
compatibility rule on every path, and everything that shapes the motion in config.json."""

import json
import shutil

import pytest
from click.testing import CliRunner

from legible.cli import main
from legible.policies import BUNDLED
from training.config import ScriptedConfig
from training.policy import TrainedPolicy, run_source
from training.run_dir import (
    RunError,
    check_compatible,
    latest_checkpoint,
    run_digest,
    run_identity,
)
from training.sources import scripted_source
from training.train_config import TrainConfig


@pytest.fixture
def run(tmp_path):
    """A copy of the bundled FastApp run, free to be edited."""
    copy = tmp_path / "somewhere" / "fastapp"
    shutil.copytree(BUNDLED / "fastapp", copy)
    return copy


def _edit_config(run, change):
    data = json.loads((run / "config.json").read_text())
    change(data)
    (run / "config.json").write_text(json.dumps(data, indent=1))


def test_a_run_has_one_identity_wherever_it_lies(run, tmp_path):
    """The identity names the method, checkpoint, config digest and weights, not the
    folder: a moved copy renders nothing again, changed weights render again."""
    ckpt = latest_checkpoint(run)
    identity = run_identity(run)
    assert identity == run_identity(BUNDLED / "fastapp")
    assert identity.startswith(f"run:fastapp:{ckpt.iteration}:{run_digest(run)}:")
    assert run_source(run).identity == identity and run_source(run).method == "fastapp"
    assert run_source(run, "robot_a").method == "robot_a"
    weights = ckpt.path / "predictor.pt"
    weights.write_bytes(weights.read_bytes() + b"\0")
    assert run_identity(run) != identity


def test_a_run_from_another_scene_is_refused_on_every_path(run):
    """The compatibility rule lives in run_source, which `legible render --run`, the demo,
    reproduce and the sweep all use."""
    _edit_config(run, lambda d: d["env"]["scene"].update(goal_radius=0.04))
    with pytest.raises(RunError, match="another scene/physics config"):
        check_compatible(run)
    with pytest.raises(RunError, match="another scene/physics config"):
        run_source(run)
    r = CliRunner().invoke(main, ["render", "--run", f"x={run}", "--set", "s", "--out", str(run.parent / "c"),
                                  "--per-category", "1"])
    assert r.exit_code == 2 and "another scene/physics config" in r.output


def test_a_different_reward_or_omega_is_not_another_scene(run):
    _edit_config(run, lambda d: d["env"].update(omega=55.0))
    assert check_compatible(run).env.legibility_weight == 55.0


def test_the_scripted_base_settings_are_in_the_config_and_drive_the_policy(run):
    """ScriptedConfig shapes every bundled policy's motion: it is in a new run's
    config.json (so in its digest), an old run without it reads the defaults, and the
    policy's base plans with the run's settings."""
    assert "scripted" in TrainConfig().to_dict()
    written = json.loads((run / "config.json").read_text())
    assert written["scripted"] == TrainConfig().to_dict()["scripted"]  # the bundled run's
    assert TrainedPolicy(run).base.config == ScriptedConfig()

    def as_if_trained_with_it() -> None:
        for state in run.glob("checkpoints/*/state.json"):
            data = json.loads(state.read_text())
            state.write_text(json.dumps({**data, "config_digest": run_digest(run)}))

    _edit_config(run, lambda d: d.pop("scripted"))  # a run written before the field
    as_if_trained_with_it()
    assert TrainedPolicy(run).base.config == ScriptedConfig()
    digest = run_digest(run)
    _edit_config(run, lambda d: d.update(scripted={"aim_offset": 0.03}))
    assert run_digest(run) != digest  # the checkpoints' digest no longer agrees: refused
    with pytest.raises(RunError, match="different config"):
        TrainedPolicy(run)
    as_if_trained_with_it()
    assert TrainedPolicy(run).base.config == ScriptedConfig(aim_offset=0.03)


def test_the_scripted_source_names_its_seed_and_settings():
    base = scripted_source()
    assert scripted_source().identity == base.identity
    assert scripted_source(seed=1).identity != base.identity
    assert scripted_source(config=ScriptedConfig(aim_offset=0.03)).identity != base.identity
    assert scripted_source("practice").method == "practice"
    controller = scripted_source(seed=4, config=ScriptedConfig(ik_seeds=3)).make_controller()
    assert (controller.seed, controller.config.ik_seeds) == (4, 3)


def test_a_first_iteration_is_copied_only_into_a_new_run_that_would_train_it(tmp_path):
    """`copy_first_iteration` (the sweep's shared iteration 1): a run of another method with
    the same config takes it and resumes from it; a run whose iteration 1 would differ, or
    that has checkpoints of its own, is refused with the reason."""
    from training.joint import train
    from training.run_dir import (
        RunError,
        check_checkpoint,
        checkpoints,
        copy_first_iteration,
        first_iteration_key,
        start_run,
    )
    from training.train_config import train_config

    tiny = {"iterations": 2, "updates_per_iteration": 1, "envs": 2, "n_steps": 8,
            "predictor_steps": 2, "seed": 3}
    fast, eff = (train_config({**tiny, "reward": r}) for r in ("fastapp", "effdist"))
    other = train_config({**tiny, "reward": "effdist", "seed": 4})
    assert first_iteration_key(fast) == first_iteration_key(eff)
    assert first_iteration_key(fast) != first_iteration_key(other)
    donor = tmp_path / "donor"
    start_run(fast, donor)
    train(donor, iterations=1, progress=False)
    shared = tmp_path / "shared" / "copy"
    copy_first_iteration(donor, shared)  # a folder that is no run yet gets the config too
    assert (shared / "config.json").read_text() == (donor / "config.json").read_text()
    taker = tmp_path / "taker"
    start_run(eff, taker)
    copy_first_iteration(shared, taker)
    [ckpt] = checkpoints(taker)
    assert ckpt.iteration == 1 and check_checkpoint(ckpt)["iteration"] == 1
    rows = (taker / "metrics.csv").read_text().splitlines()
    assert rows == (donor / "metrics.csv").read_text().splitlines() and len(rows) > 2
    train(taker, progress=False)  # resumes from the copy as from its own
    assert [c.iteration for c in checkpoints(taker)] == [1, 2]
    with pytest.raises(RunError, match="has checkpoints already"):
        copy_first_iteration(shared, taker)
    stranger = tmp_path / "stranger"
    start_run(other, stranger)
    with pytest.raises(RunError, match="would not train the iteration 1"):
        copy_first_iteration(shared, stranger)
    assert not checkpoints(stranger)
