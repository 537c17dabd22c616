"""Figures of the analysis, each saved as PNG (for reading) and SVG (for papers).

- `box_strip`: a box plot per method with every observation jittered over it, for one
  measure, optionally one panel per scenario category;
- `correct_over_time`: the share of views whose participant has settled on the right goal
  by each point of normalised time (time ratio ≤ τ) and of normalised path travelled
  (1 − trajectory ratio ≤ τ), per method: the paper's legibility seen as a curve;
- `agreement_over_time`: people against machine observers, moment by moment and clip by
  clip (study/analysis/agreement.py).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from study.analysis.tables import LABELS, display_name  # noqa: E402

COLORS = ["#4C72B0", "#DD8452", "#55A868", "#C44E52", "#8172B3", "#937860"]


def _save(fig, stem: Path) -> list[Path]:
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    fig.savefig(paths[0], dpi=150, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    plt.close(fig)
    return paths


def _panel(ax, obs: pd.DataFrame, methods: list[str], rng: np.random.Generator) -> None:
    data = [obs.loc[obs.method == m, "value"].to_numpy() for m in methods]
    ax.boxplot([d if len(d) else [np.nan] for d in data], widths=0.55, showfliers=False,
               medianprops={"color": "black"})
    for k, d in enumerate(data, start=1):
        # every observation visible over its box: larger, more opaque, outlined, on top
        ax.scatter(k + rng.uniform(-0.18, 0.18, len(d)), d, s=18, alpha=0.7, zorder=3,
                   color=COLORS[(k - 1) % len(COLORS)], edgecolors="white", linewidths=0.4)
    ax.set_xticks(range(1, len(methods) + 1), [display_name(m) for m in methods])
    ax.grid(axis="y", alpha=0.3)


def box_strip_figure(obs: pd.DataFrame, measure: str, methods: list[str],
                     by_category: bool = False):
    """Box plot with the points over it, per method (and per category when asked)."""
    sel = obs[obs.measure == measure]
    rng = np.random.default_rng(0)  # fixed jitter: the same data draw the same figure
    groups = sorted(c for c in sel.category.unique() if c) if by_category else [None]
    fig, axes = plt.subplots(1, len(groups), figsize=(3.2 * len(groups) + 0.8, 3.6),
                             sharey=True, squeeze=False)
    for ax, group in zip(axes[0], groups):
        _panel(ax, sel if group is None else sel[sel.category == group], methods, rng)
        ax.set_title(group.replace("_", " ") if group else LABELS[measure])
    axes[0][0].set_ylabel(LABELS[measure])
    return fig


def box_strip(obs: pd.DataFrame, measure: str, methods: list[str], stem: Path,
              by_category: bool = False) -> list[Path]:
    return _save(box_strip_figure(obs, measure, methods, by_category), stem)


def correct_over_time(responses: pd.DataFrame, methods: list[str], stem: Path) -> list[Path]:
    views = responses[responses["exclusion_reason"] != "practice"]  # NaN (no reason) is kept
    views = views[views["view_status"] == "completed"]
    tau = np.linspace(0, 1, 101)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for k, method in enumerate(methods):
        r = views[views["method"].astype(str) == method]
        if not len(r):
            continue
        eff = r["effective"].astype(bool).to_numpy()
        time_at = np.where(eff, pd.to_numeric(r["time_ratio"], errors="coerce"), np.inf)
        path_at = np.where(eff, 1 - pd.to_numeric(r["trajectory_ratio"], errors="coerce"), np.inf)
        for ax, at in zip(axes, (time_at, path_at)):
            ax.plot(tau, (at[None, :] <= tau[:, None]).mean(axis=1), color=COLORS[k % len(COLORS)],
                    label=f"{display_name(method)} (n = {len(r)})")
    axes[0].set_xlabel("normalised time of the motion")
    axes[1].set_xlabel("share of the path travelled")
    axes[0].set_ylabel("views settled on the right goal")
    for ax in axes:
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[1].legend(loc="lower right", fontsize=8)
    return _save(fig, stem)


def agreement_over_time(results, stem: Path) -> list[Path]:
    """Per observer (study/analysis/agreement.py), the share of views in which the person
    names the observer's goal at each moment of normalised time (left), and per clip the
    people's median trajectory ratio against the observer's (right)."""
    fig, (time_ax, clip_ax) = plt.subplots(1, 2, figsize=(9.5, 3.8))
    for k, a in enumerate(results):
        color = COLORS[k % len(COLORS)]
        time_ax.plot(a.over_time.u, a.over_time.share, color=color, marker="o", ms=3,
                     label=f"{a.observer}: κ = {a.kappa:.2f} ({a.views} views)")
        clip_ax.scatter(a.per_clip.observer_ratio, a.per_clip.people_ratio, s=14, color=color,
                        alpha=0.7, label=f"{a.observer}: ρ = {a.rho:.2f}")
    time_ax.set_xlabel("normalised time of the motion")
    time_ax.set_ylabel("views naming the observer's goal")
    time_ax.set_xlim(0, 1)
    time_ax.set_ylim(0, 1.02)
    time_ax.legend(loc="lower right", fontsize=8)
    clip_ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls=":")
    clip_ax.set_xlabel("observer's trajectory ratio (per clip)")
    clip_ax.set_ylabel("people's median trajectory ratio")
    clip_ax.set_xlim(0, 1)
    clip_ax.set_ylim(0, 1)
    clip_ax.legend(loc="upper left", fontsize=8)
    for ax in (time_ax, clip_ax):
        ax.grid(alpha=0.3)
    return _save(fig, stem)


def calibration_fit(surface: np.ndarray, betas: np.ndarray, thresholds: np.ndarray,
                    resamples: pd.DataFrame, point: dict, cut: float, views: pd.DataFrame,
                    stem: Path) -> list[Path]:
    """`legible calibrate`'s picture: left, the profile log-likelihood over (β, τ) below its
    maximum, the profile interval's contour, the bootstrap fits and the estimate (a long
    thin valley is β and τ trading against each other), or over τ alone where β was held;
    right, each view's first guess against the fitted observer's, by category (on the
    diagonal where the model holds)."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.6))
    if len(betas) == 1:
        _threshold_profile(left, surface[0] - surface.max(), thresholds, resamples, point, cut)
    else:
        _likelihood_valley(fig, left, surface, betas, thresholds, resamples, point, cut)
    for k, (category, g) in enumerate(views.groupby("category", sort=True)):
        right.scatter(g["predicted_s"], g["observed_s"], s=10, alpha=0.5,
                      color=COLORS[k % len(COLORS)], label=category.replace("_", " "))
    lo = float(min(views["predicted_s"].min(), views["observed_s"].min()))
    hi = float(max(views["predicted_s"].max(), views["observed_s"].max()))
    right.plot([lo, hi], [lo, hi], color="black", linewidth=1)
    right.set_xlabel("fitted observer's first guess (motion s)")
    right.set_ylabel("person's first guess (motion s)")
    right.set_title(f"{len(views)} views")
    right.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, stem)


def _likelihood_valley(fig, ax, surface: np.ndarray, betas: np.ndarray,
                       thresholds: np.ndarray, resamples: pd.DataFrame, point: dict,
                       cut: float) -> None:
    rel = np.maximum(surface - surface.max(), -30.0).T  # (T, B)
    mesh = ax.pcolormesh(betas, thresholds, rel, cmap="viridis", shading="nearest")
    ax.contour(betas, thresholds, rel, levels=[-cut], colors="white", linewidths=1.2)
    ax.scatter(resamples["beta"], resamples["threshold"], s=8, c="#DD8452", alpha=0.5,
               label="bootstrap fits")
    ax.scatter([point["beta"]], [point["threshold"]], marker="*", s=180, c="red",
               edgecolors="black", label="estimate")
    ax.set_xscale("log")
    near = np.argwhere(rel > -30.0)  # zoom on the valley (with a margin of a few cells)
    t_lo, b_lo = np.maximum(near.min(axis=0) - 3, 0)
    t_hi, b_hi = np.minimum(near.max(axis=0) + 3, [len(thresholds) - 1, len(betas) - 1])
    ax.set_xlim(betas[b_lo], betas[b_hi])
    ax.set_ylim(thresholds[t_lo], thresholds[t_hi])
    ax.set_xlabel("β (1/m)")
    ax.set_ylabel("commit threshold τ")
    ax.set_title("log-likelihood below its maximum (white: the interval)")
    ax.legend(loc="lower right", fontsize=8)
    fig.colorbar(mesh, ax=ax, label="Δ log-likelihood (floor −30)")


def _threshold_profile(ax, profile: np.ndarray, thresholds: np.ndarray,
                       resamples: pd.DataFrame, point: dict, cut: float) -> None:
    """The profile log-likelihood over τ alone (β held: the seq2seq observer's scale), the
    interval's cut-off and the bootstrap fits as ticks."""
    ax.plot(thresholds, np.maximum(profile, -30.0), color=COLORS[0])
    ax.axhline(-cut, color="grey", linestyle="--", linewidth=1, label="interval cut-off")
    if len(resamples):
        ax.plot(resamples["threshold"], np.full(len(resamples), -29.0), "|", color="#DD8452",
                alpha=0.5, label="bootstrap fits")
    ax.axvline(point["threshold"], color="red", linewidth=1.2, label="estimate")
    ax.set_xlabel("commit threshold τ")
    ax.set_ylabel("Δ log-likelihood (floor −30)")
    ax.set_title(f"log-likelihood below its maximum (β held at {point['beta']:g}/m)")
    ax.legend(loc="lower right", fontsize=8)


def paper_fit_figure(predicted: dict, stem: Path) -> list[Path]:
    """`legible calibrate --paper`'s picture: per method, the paper's mean ± SD of each
    ratio beside the fitted observer's prediction."""
    measures = [m for m in ("trajectory_ratio", "time_ratio")]
    fig, axes = plt.subplots(1, len(measures), figsize=(9, 3.8))
    methods = list(predicted)
    x = np.arange(len(methods))
    for ax, measure in zip(axes, measures):
        ours = [predicted[m][measure] for m in methods]
        ax.errorbar(x - 0.1, [o[2] for o in ours], yerr=[o[3] for o in ours], fmt="o",
                    color=COLORS[0], capsize=4, label="paper (M ± SD)")
        ax.errorbar(x + 0.1, [o[0] for o in ours], yerr=[o[1] for o in ours], fmt="s",
                    color=COLORS[1], capsize=4, label="calibrated observer")
        ax.set_xticks(x, [display_name(m) for m in methods])
        ax.set_title(LABELS.get(measure, measure))
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, stem)
