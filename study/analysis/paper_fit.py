"""The observer calibrated on a paper's published summaries (`legible calibrate --paper`):
the Bayes (or seq2seq) observer and person (study/analysis/person.py) whose bots, on a clip set, would
give the paper's Table II — the mean and SD of the trajectory and time ratios per method —
and its accuracy (effective responses out of those shown).

The prediction for a parameter setting is computed, not simulated, so that the fit is
smooth and repeatable: on each clip the noise-free observer's last change of mind T (its
settled guess; D where it never commits) is where an effective view's t_c lies, plus the
delay and its normal spread, t_c = T + d + σZ; the ratios follow from the clip's path
(Gauss–Hermite quadrature over Z). A clip on which the observer settles on a wrong goal
gives no effective view; a lapse (ε) turns the final guess wrong with probability ε. Two
simplifications, both small where lapses are rare: a lapse on an earlier guess is taken not
to move t_c, and the timing spread not to reorder guesses.

The fit minimises the summaries' χ² (each mean against its standard error SD/√n, each SD
against SD/√(2n), each accuracy against its binomial error) over a grid of β and τ, and d, σ
and ε nested; its intervals are the values whose profile χ² lies within χ²₁(level) of the
minimum. Motor noise is not in a summary table: it stays 0.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from study.analysis.calibration import CalibrationError, confidence
from study.analysis.manifest import ClipTrack
from study.analysis.person import end_goal
from study.config import CalibratedObserver, CalibrationConfig, PersonNoise
from study.paper import paper_results

#: The grids of the paper fit (coarser than a study's: a summary fit is smooth).
BETAS = np.geomspace(0.5, 60.0, 24)
THRESHOLDS = np.round(np.arange(0.35, 0.99 + 1e-9, 0.03), 6)
DELAYS = np.round(np.arange(0.0, 2.5 + 1e-9, 0.1), 6)
SPREADS = np.round(np.arange(0.05, 1.25 + 1e-9, 0.1), 6)
LAPSES = np.round(np.arange(0.0, 0.5 + 1e-9, 0.005), 6)
#: Gauss–Hermite nodes over the delay's spread, and the normalised-time grid on which each
#: clip's trajectory ratio is tabulated.
NODES = 10
RATIO_GRID = 401
MEASURES = ("trajectory_ratio", "time_ratio")


def settled(track: ClipTrack, betas: NDArray[np.float64], thresholds: NDArray[np.float64],
            observer: str = "bayes", predictor=None
            ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """(B, T) each: the time of the observer's last change of guess (D where it never
    commits) and the goal it settles on, for every β and τ. Its guess at a frame is the most
    probable goal of the last frame whose largest posterior reached τ (the most probable goal
    does not depend on β), so the settled goal is that of the last such frame, and the last
    change the first such frame after the last one that named another goal."""
    times, best, top = confidence(track, betas, observer, predictor)
    hit = top[:, :, None] >= thresholds[None, None, :]  # (B, F, T)
    n = hit.shape[1]
    ever = hit.any(axis=1)
    last_hit = n - 1 - hit[:, ::-1].argmax(axis=1)
    final = best[last_hit]  # (B, T)
    other = hit & (best[None, :, None] != final[:, None, :])
    any_other = other.any(axis=1)
    last_other = np.where(any_other, n - 1 - other[:, ::-1].argmax(axis=1), -1)
    after = hit & (np.arange(n)[None, :, None] > last_other[:, None, :])
    first_after = after.argmax(axis=1)
    return (np.where(ever, times[first_after], track.duration_s),
            np.where(ever, final, end_goal(track)))


def path_left(track: ClipTrack, u: float) -> float:
    """The trajectory ratio of a guess settled at normalised motion time u (its time ratio):
    the share of the clip's path still ahead then. A property of the motion's speed profile
    alone: an observer that settles at time ratio u leaves exactly this."""
    total = float(np.interp(track.duration_s, track.times, track.path_length))
    return 1.0 - float(np.interp(u * track.duration_s, track.times, track.path_length)) / total


def _ratio_table(track: ClipTrack) -> NDArray[np.float64]:
    """The trajectory ratio at normalised motion times 0..1 (RATIO_GRID points)."""
    u = np.linspace(0.0, 1.0, RATIO_GRID)
    total = float(np.interp(track.duration_s, track.times, track.path_length))
    return 1.0 - np.interp(u * track.duration_s, track.times, track.path_length) / total


@dataclass(frozen=True)
class PaperFit:
    """The observer fitted to the paper, its predicted summaries and their χ²."""

    model: CalibratedObserver
    chi2: float
    #: method → measure → (predicted M, predicted SD, paper M, paper SD); and accuracy.
    predicted: dict[str, dict[str, tuple[float, float, float, float]]]
    clips: int
    #: method → the mean trajectory ratio of these clips at the paper's mean time ratio:
    #: what the motions' speed profile allows, whatever the observer (the report's "why").
    reachable: dict[str, float]

    def summary_lines(self) -> list[str]:
        lines = [f"fitted to the paper's Table II on {self.clips} clips (χ² {self.chi2:.1f}); "
                 f"{self.model.level:.0%} intervals:"]
        for name, value in self.model.parameters().items():
            lo, hi = self.model.intervals.get(name, (math.nan, math.nan))
            lines.append(f"  {name:<18}{value:>9.3f}   [{lo:.3f}, {hi:.3f}]")
        lines.append(f"  {'method':<10}{'measure':<18}{'ours M':>8}{'paper M':>9}"
                     f"{'ours SD':>9}{'paper SD':>10}")
        for method, per in self.predicted.items():
            for measure, (m, sd, pm, psd) in per.items():
                lines.append(f"  {method:<10}{measure:<18}{m:>8.3f}{pm:>9.3f}{sd:>9.3f}"
                             f"{psd:>10.3f}")
        lines.append("  the motions' own limit: the trajectory ratio these clips have at the "
                     "paper's time ratio (any observer settling then):")
        for method, ratio in self.reachable.items():
            paper = self.predicted[method]["trajectory_ratio"][2]
            lines.append(f"  {method:<10}{ratio:>8.3f} (paper {paper:.3f})")
        return lines

    def plot(self, path) -> Path:
        from study.analysis.plots import paper_fit_figure

        return paper_fit_figure(self.predicted, Path(path).with_suffix(""))[0]


def _summaries(times: NDArray[np.float64], ok: NDArray[np.bool_], durations, tables,
               delays, spreads):
    """Per delay and spread (D, S): each measure's mean and SD over the clips' effective
    views (ok), the clips weighted equally."""
    z, w = np.polynomial.hermite_e.hermegauss(NODES)
    w = w / w.sum()
    u = (times[:, None, None, None] + delays[None, :, None, None]
         + spreads[None, None, :, None] * z[None, None, None, :]) / durations[:, None, None, None]
    u = np.clip(u, 0.0, 1.0)  # (C, D, S, J)
    pos = u * (RATIO_GRID - 1)
    lo = np.minimum(pos.astype(np.int64), RATIO_GRID - 2)
    frac = pos - lo
    rows = np.arange(len(times))[:, None, None, None]
    traj = tables[rows, lo] * (1 - frac) + tables[rows, lo + 1] * frac
    out = {}
    k = max(int(ok.sum()), 1)
    for name, r in (("trajectory_ratio", traj), ("time_ratio", u)):
        mean_c = (r * w).sum(axis=-1)  # (C, D, S)
        sq_c = (r ** 2 * w).sum(axis=-1)
        m = (mean_c * ok[:, None, None]).sum(axis=0) / k
        sd = np.sqrt(np.maximum((sq_c * ok[:, None, None]).sum(axis=0) / k - m ** 2, 0.0))
        out[name] = (m, sd)
    return out


def fit_paper(tracks: Mapping[str, ClipTrack],
              config: CalibrationConfig = CalibrationConfig(), observer: str = "bayes",
              predictor: str | None = None) -> PaperFit:
    """The observer (`bayes`, or `seq2seq` with a run's or a predictor.pt's `predictor`)
    whose bots give the paper's Table II on `tracks` (module docstring)."""
    from study.analysis.observers import load_predictor

    loaded = load_predictor(predictor) if observer == "seq2seq" else None
    betas = BETAS if observer == "bayes" else config.beta_grid(observer)
    paper = paper_results()
    methods = [m for m in paper.table2["time_ratio"] if any(t.method == m for t in
                                                           tracks.values())]
    missing = sorted(set(paper.table2["time_ratio"]) - set(methods))
    if missing:
        raise CalibrationError(f"the clips have no {', '.join(missing)}: the paper's Table II "
                               "is fitted on clips of all its methods")
    shown = paper.participants * 15  # the protocol's clips per method and participant
    per_method = {}
    for m in methods:
        chosen = [t for t in tracks.values() if t.method == m]
        pairs = [settled(t, betas, THRESHOLDS, observer, loaded) for t in chosen]
        per_method[m] = (np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs]) == np.array(
            [t.true_goal for t in chosen])[:, None, None],
            np.array([t.duration_s for t in chosen]), np.stack([_ratio_table(t) for t in chosen]))
    n_cells = (len(betas), len(THRESHOLDS))
    # χ² per cell, delay and spread (the ratios), and per cell and lapse (the accuracies)
    ratio_chi = np.zeros((*n_cells, len(DELAYS), len(SPREADS)))
    acc_chi = np.zeros((*n_cells, len(LAPSES)))
    for m in methods:
        at, right, durations, tables = per_method[m]
        n = paper.effective_responses[m]
        acc = n / shown
        observer_acc = right.mean(axis=0)  # (B, T)
        predicted_acc = observer_acc[..., None] * (1 - LAPSES)
        acc_chi += (predicted_acc - acc) ** 2 / (acc * (1 - acc) / shown)
        for b in range(len(betas)):
            for t in range(len(THRESHOLDS)):
                s = _summaries(at[:, b, t], right[:, b, t], durations, tables, DELAYS, SPREADS)
                for measure in MEASURES:
                    pm, psd = paper.table2[measure][m][:2]
                    mean, sd = s[measure]
                    ratio_chi[b, t] += ((mean - pm) / (psd / math.sqrt(n))) ** 2 \
                        + ((sd - psd) / (psd / math.sqrt(2 * n))) ** 2
    total = ratio_chi.min(axis=(2, 3)) + acc_chi.min(axis=2)  # (B, T)
    bi, ti = np.unravel_index(int(total.argmin()), n_cells)
    di, si = np.unravel_index(int(ratio_chi[bi, ti].argmin()), ratio_chi.shape[2:])
    ei = int(acc_chi[bi, ti].argmin())
    best = (float(total[bi, ti]), (bi, ti, di, si, ei))
    cut = best[0] + float(chi2.ppf(config.level, 1))
    ratio_cell = ratio_chi.min(axis=(2, 3))  # (B, T): each part at its best elsewhere
    acc_cell = acc_chi.min(axis=2)
    profiles = {
        "beta": (betas, (ratio_cell + acc_cell).min(axis=1)),
        "threshold": (THRESHOLDS, (ratio_cell + acc_cell).min(axis=0)),
        "reaction_delay_s": (DELAYS, (ratio_chi.min(axis=3) + acc_cell[..., None])
                             .min(axis=(0, 1))),
        "delay_sd_s": (SPREADS, (ratio_chi.min(axis=2) + acc_cell[..., None]).min(axis=(0, 1))),
        "noise": (LAPSES, (acc_chi + ratio_cell[..., None]).min(axis=(0, 1))),
    }
    intervals = {}
    for name, (grid, profile) in profiles.items():
        if len(grid) == 1:
            continue  # held (the seq2seq observer's β)
        inside = np.flatnonzero(profile <= cut)
        intervals[name] = (float(grid[inside.min()]), float(grid[inside.max()]))
    model = CalibratedObserver(
        float(betas[bi]), float(THRESHOLDS[ti]), float(DELAYS[di]),
        PersonNoise(float(LAPSES[ei]), 0.0, float(SPREADS[si])), intervals, config.level,
        {"source": paper.citation, "method": "the paper's Table II means and SDs of the "
         "trajectory and time ratios and its accuracies, matched by χ² on the clips given",
         "clips": len(tracks), "chi2": best[0]},
        observer, predictor if observer == "seq2seq" else None)
    predicted: dict[str, dict[str, tuple[float, float, float, float]]] = {}
    for m in methods:
        at, right, durations, tables = per_method[m]
        s = _summaries(at[:, bi, ti], right[:, bi, ti], durations, tables,
                       DELAYS[[di]], SPREADS[[si]])
        predicted[m] = {meas: (float(s[meas][0][0, 0]), float(s[meas][1][0, 0]),
                               *paper.table2[meas][m][:2]) for meas in MEASURES}
        acc = float(right[:, bi, ti].mean() * (1 - LAPSES[ei]))
        predicted[m]["accuracy"] = (acc, math.nan, paper.effective_responses[m] / shown,
                                    math.nan)
    reachable = {m: float(np.mean([path_left(t, paper.table2["time_ratio"][m][0])
                                   for t in tracks.values() if t.method == m]))
                 for m in methods}
    model.fitted_on.update({
        "predicted": {m: {k: [round(v, 4) if math.isfinite(v) else None for v in vals]
                          for k, vals in per.items()} for m, per in predicted.items()},
        "predicted_columns": ["ours_M", "ours_SD", "paper_M", "paper_SD"],
        "reachable_trajectory_ratio": {m: round(v, 4) for m, v in reachable.items()}})
    return PaperFit(model, best[0], predicted, len(tracks), reachable)
