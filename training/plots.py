"""Training figures: the paper's Fig. 7 (learning curves) and Fig. 6 (paths of the methods)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from contracts.methods import display_name  # noqa: E402
from training.recording import Episode, record  # noqa: E402
from training.scenarios import Scenario  # noqa: E402
from training.sources import Source, source_env  # noqa: E402


def plot_training(metrics_csv: Path, out: Path) -> None:
    """Predictor validation loss per iteration; task and legibility reward, success and
    collision rate per update."""
    if not metrics_csv.exists():
        return
    df = pd.read_csv(metrics_csv)
    ppo = df[(df["kind"] == "ppo") & df["task_reward"].notna()]
    pred = df[df["kind"] == "predictor"]
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.6))
    ax = axes[0]
    if len(pred):
        ax.plot(pred["iteration"], pred["predictor_val_loss"], "o-", label="validation")
        ax.plot(pred["iteration"], pred["predictor_train_loss"], "s--", alpha=0.6, label="train")
        ax.legend()
    ax.set(title="Predictor loss (MSE, z-scored)", xlabel="iteration", ylabel="loss")
    for ax, column, title in ((axes[1], "task_reward", "Task reward per episode"),
                              (axes[2], "legible_reward", "Legibility reward per episode")):
        for (it, reward), part in ppo.groupby(["iteration", "reward"]):
            ax.plot(part["env_steps"], part[column], lw=1, label=f"it {it} ({reward})")
        ax.set(title=title, xlabel="environment steps")
    ax = axes[3]
    ax.plot(ppo["env_steps"], ppo["success_rate"], lw=1, label="success (training radius)")
    ax.plot(ppo["env_steps"], ppo["collision_rate"], lw=1, label="collision")
    if "arrival_distance" in ppo:
        ax.plot(ppo["env_steps"], ppo["arrival_distance"] / ppo["arrival_distance"].max(),
                "k--", lw=1, label="arrival radius (scaled)")
    ax.set(title="Episodes", xlabel="environment steps", ylim=(0, 1))
    ax.legend(fontsize=7)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def plot_paths(episodes: Mapping[str, Episode], out: Path) -> None:
    """The methods' tool-tip paths on one scenario, with goals and start (the paper's Fig. 6):
    in 3-D from the participant's side, and as a plain top view (a 2-D plot: a 3-D axis
    seen from above crowds its z tick labels)."""
    first = next(iter(episodes.values())).scenario
    goals = first.goals
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for method, ep in episodes.items():
        ax.plot(*ep.ee.T, lw=2, label=f"{display_name(method)} ({ep.outcome})")
    for g, pos in enumerate(goals):
        true = g == first.true_goal
        ax.scatter(*pos, s=160 if true else 80, c="green", marker="*" if true else "o",
                   edgecolors="k")
    ax.scatter(*first.start_ee, s=60, c="red", marker="^", label="start")
    ax.view_init(elev=25, azim=-150)
    ax.set(title="participant's side", xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    ax.set_box_aspect(np.ptp(np.vstack([goals, *[e.ee for e in episodes.values()]]),
                             axis=0) + 1e-3)
    top = fig.add_subplot(1, 2, 2)
    for method, ep in episodes.items():
        top.plot(ep.ee[:, 1], ep.ee[:, 0], lw=2, label=display_name(method))
    for g, pos in enumerate(goals):
        true = g == first.true_goal
        top.scatter(pos[1], pos[0], s=220 if true else 110, c="green",
                    marker="*" if true else "o", edgecolors="k", zorder=3)
    top.scatter(first.start_ee[1], first.start_ee[0], s=70, c="red", marker="^", zorder=3)
    top.set(title="from above (robot at the top, participant at the bottom)",
            xlabel="y (m): the participant's left to right", ylabel="x (m)", aspect="equal")
    top.invert_yaxis()  # the participant, at large x, looks up the page towards the robot
    top.grid(alpha=0.3)
    fig.axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle(f"scenario {first.key()} (true goal: star)")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def fig6(sources: Sequence[Source], candidates: Iterable[Scenario],
         out: Path) -> dict[str, Episode]:
    """The paper's Fig. 6: every source's path on one scenario, drawn into `out`. The first
    candidate on which all of them succeed is drawn (an example, as the paper's), else the
    last one tried; returns the drawn episodes by method. Each controller runs in its own
    env config (a trained policy's run's)."""
    agents = [(s.method, s.make_controller()) for s in sources]
    episodes: dict[str, Episode] = {}
    for sc in candidates:
        episodes = {m: record([sc], a, source_env(a))[0] for m, a in agents}
        if all(e.outcome == "success" for e in episodes.values()):
            break
    if not episodes:
        raise ValueError("fig6 needs at least one candidate scenario")
    plot_paths(episodes, out)
    return episodes
