"""The analysis side's settings, each default declared once: the machine observers, the
bots that play participants, and the power planner. Plain dataclasses (no numpy, pandas or
scipy), so the command line builds its --help defaults from them without loading the
analysis."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from contracts.names import OBSERVER_BETA

#: The significance level of every test the analysis reports (Tables III, H1/H2, power).
ALPHA = 0.05


@dataclass(frozen=True)
class ObserverConfig:
    reaction_delay_s: float = 0.3
    beta: float = OBSERVER_BETA  # rationality (1/m): contracts/names.py
    threshold: float = 0.6  # bayes: the probability at which it commits to a guess
    #: seq2seq: a training run directory (its latest predictor) or a predictor.pt file.
    predictor: str | None = None
    #: seq2seq: its confidence's scale (1/m of the forecast's miss) and the probability at
    #: which it commits; 0 (the default): it names the goal nearest the forecast at every
    #: frame (study/analysis/observers.py). The scale is twice the Bayes observer's: the
    #: forecasts' misses differ by more than detours do, and at 20/m the most confident
    #: frame of every bundled study clip lies above 0.92, so a threshold anywhere in its
    #: range means something (at 10/m a tenth of them never reach 0.8).
    seq2seq_beta: float = 20.0
    seq2seq_threshold: float = 0.0


#: How long a simulated participant takes to act on what it sees (s): slower than the
#: observers' default, which measures the motion rather than a person.
BOT_REACTION_DELAY_S = 0.6


@dataclass(frozen=True)
class PersonNoise:
    """How a person's guesses scatter around the observer's (study/analysis/person.py):
    what the bots play and `legible calibrate` fits."""

    #: Probability that a guess is replaced by a random other goal (a distracted person).
    noise: float = 0.0
    #: SD (px) of where a stroke's circle lands around the goal, and of each point around
    #: the circle: a hand's tremor and aim, so a stroke may miss its ball.
    motor_noise_px: float = 0.0
    #: SD (s) of a guess's time around the observer's reaction delay.
    delay_sd_s: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.noise <= 1.0:
            raise ValueError(f"noise is a probability in [0, 1], got {self.noise}")
        if self.motor_noise_px < 0 or self.delay_sd_s < 0:
            raise ValueError("motor noise (px) and the delay's SD (s) are SDs (≥ 0)")


@dataclass(frozen=True)
class BotConfig:
    #: Observers the bots play, dealt out in turn (bot k plays observers[k % len]).
    observers: tuple[str, ...] = ("bayes",)
    observer_config: ObserverConfig = field(
        default_factory=lambda: ObserverConfig(reaction_delay_s=BOT_REACTION_DELAY_S))
    person: PersonNoise = field(default_factory=PersonNoise)
    #: Share of bots that guess one random goal at a random time on every clip.
    careless: float = 0.0
    #: Share of bots that leave in the middle of a random block and never come back.
    dropout: float = 0.0
    realtime: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.observers:
            raise ValueError("give at least one observer")
        for share in (self.careless, self.dropout):
            if not 0.0 <= share <= 1.0:
                raise ValueError(f"shares and probabilities lie in [0, 1], got {share}")


#: The power a study is planned for.
POWER = 0.8


@dataclass(frozen=True)
class PowerConfig:
    alpha: float = ALPHA
    power: float = POWER
    #: Resampled studies per participant count tried; 0: the normal approximation only
    #: (what the dashboard shows on every page view).
    simulations: int = 200
    seed: int = 0
    #: Observations per method a pseudo-participant gets (the protocol's 3 × 5 clips).
    clips_per_method: int = 15

    def __post_init__(self) -> None:
        if not (0 < self.alpha < 1 and 0 < self.power < 1):
            raise ValueError("alpha and power lie strictly between 0 and 1")
        if self.simulations < 0 or self.clips_per_method < 1:
            raise ValueError("simulations must be ≥ 0 and clips per method ≥ 1")


@dataclass(frozen=True)
class CalibrationConfig:
    """`legible calibrate`'s grid and intervals (study/analysis/calibration.py)."""

    #: β (1/m) from, to, and how many values, spaced evenly on a log scale (3 % apart:
    #: finer than the fit's own spread with a study's worth of views).
    beta_range: tuple[float, float] = (0.5, 60.0)
    betas: int = 160
    #: Commit thresholds from, to, step: from just over 1/3 (three goals: below it the
    #: observer commits at once) to 0.99.
    threshold_range: tuple[float, float, float] = (0.34, 0.99, 0.005)
    #: Participant bootstrap resamples for the intervals (0: no intervals).
    bootstrap: int = 400
    level: float = 0.95
    seed: int = 0

    def __post_init__(self) -> None:
        lo, hi = self.beta_range
        t_lo, t_hi, step = self.threshold_range
        if not (0 < lo < hi and self.betas >= 2 and 0 < t_lo < t_hi < 1 and step > 0):
            raise ValueError("the grids need 0 < low < high (β), 0 < low < high < 1 "
                             "(threshold), at least two βs and a positive step")
        if self.bootstrap < 0 or not 0 < self.level < 1:
            raise ValueError("bootstrap resamples are ≥ 0 and the level lies in (0, 1)")

    def beta_grid(self, observer: str = "bayes"):
        """The βs fitted: the grid for the Bayes observer; for the seq2seq observer its own
        scale alone (ObserverConfig.seq2seq_beta), the threshold being what is fitted: with
        both free they trade against each other along a valley (one study of 15 people
        left β anywhere in 7–60/m), while a study needs its threshold and delay."""
        import numpy as np

        if observer == "seq2seq":
            return np.array([ObserverConfig().seq2seq_beta])
        return np.geomspace(*self.beta_range, self.betas)

    def threshold_grid(self):
        import numpy as np

        lo, hi, step = self.threshold_range
        return np.round(np.arange(lo, hi + step / 2, step), 6)


#: How many simulated people play a calibrated observer in `legible analyze` and `legible
#: power` (each a session's worth of clips): enough that a resampled study of a few dozen
#: participants draws from many.
SIMULATED_PEOPLE = 60

#: `--observer calibrated:FILE`: an observer file of `legible calibrate`, or the name of one
#: shipped in study/observers/ (`calibrated:paper`, fitted to the paper's Table II).
CALIBRATED_PREFIX = "calibrated:"
#: The parameters a calibration fits, in the order it reports them: the Bayes observer's
#: (ObserverConfig's fields) and the person's noise around it (PersonNoise's).
CALIBRATED_PARAMETERS = ("beta", "threshold", "reaction_delay_s", "delay_sd_s", "noise",
                         "motor_noise_px")
OBSERVER_FILE_FORMAT = "legible-observer/1"


class ObserverFileError(ValueError):
    """An observer file that cannot be read, with what is wrong in it."""


#: The observers a calibration can fit: those that commit by a confidence over the goals.
CALIBRATED_OBSERVERS = ("bayes", "seq2seq")


@dataclass(frozen=True)
class CalibratedObserver:
    """A Bayes (or seq2seq) observer with a person's noise around it, as `legible calibrate`
    fitted it: its parameters, their intervals, and what they were fitted on. Read and
    written as one JSON file (`OBSERVER_FILE_FORMAT`), so simulate, power, analyze and
    reproduce play the same fitted person. `beta` and `threshold` are the observer's own:
    the Bayes observer's rationality and commit threshold, or the seq2seq observer's
    confidence scale and threshold (ObserverConfig.seq2seq_beta, seq2seq_threshold)."""

    beta: float
    threshold: float
    reaction_delay_s: float
    person: PersonNoise
    #: parameter → (low, high) at `level`; a parameter the fit held fixed has none.
    intervals: dict[str, tuple[float, float]] = field(default_factory=dict)
    level: float = 0.95
    fitted_on: dict = field(default_factory=dict)
    observer: str = "bayes"
    #: seq2seq: the run (or predictor.pt) whose forecasts it reads, as given to the fit.
    predictor: str | None = None

    def __post_init__(self) -> None:
        if self.observer not in CALIBRATED_OBSERVERS:
            raise ValueError(f"a calibrated observer is one of {', '.join(CALIBRATED_OBSERVERS)}"
                             f", not {self.observer!r}")
        if self.observer == "seq2seq" and not self.predictor:
            raise ValueError("a calibrated seq2seq observer names its predictor")

    def observer_config(self) -> ObserverConfig:
        if self.observer == "seq2seq":
            return ObserverConfig(reaction_delay_s=self.reaction_delay_s,
                                  predictor=self.predictor, seq2seq_beta=self.beta,
                                  seq2seq_threshold=self.threshold)
        return ObserverConfig(reaction_delay_s=self.reaction_delay_s, beta=self.beta,
                              threshold=self.threshold)

    def bots(self, base: BotConfig) -> BotConfig:
        """`base`'s bots (how many are careless or leave, their seed) playing this observer
        and person in place of base's observers, delay and noise."""
        return dataclasses.replace(base, observers=(self.observer,),
                                   observer_config=self.observer_config(), person=self.person)

    def parameters(self) -> dict[str, float]:
        """Every fitted parameter by name (CALIBRATED_PARAMETERS' order)."""
        values = {"beta": self.beta, "threshold": self.threshold,
                  "reaction_delay_s": self.reaction_delay_s,
                  "delay_sd_s": self.person.delay_sd_s, "noise": self.person.noise,
                  "motor_noise_px": self.person.motor_noise_px}
        return {k: values[k] for k in CALIBRATED_PARAMETERS}

    def to_json(self) -> dict:
        return {"format": OBSERVER_FILE_FORMAT, "observer": self.observer,
                **({"predictor": self.predictor} if self.predictor else {}),
                "parameters": self.parameters(),
                "intervals": {k: list(v) for k, v in self.intervals.items()},
                "level": self.level, "fitted_on": self.fitted_on}

    @classmethod
    def from_json(cls, data: dict, where: str = "observer file") -> CalibratedObserver:
        if not isinstance(data, dict) or data.get("format") != OBSERVER_FILE_FORMAT:
            raise ObserverFileError(f"{where}: not an observer file of `legible calibrate` "
                                    f"(its format must be {OBSERVER_FILE_FORMAT!r})")
        values = data.get("parameters", {})
        missing = [k for k in CALIBRATED_PARAMETERS if k not in values]
        if missing:
            raise ObserverFileError(f"{where}: parameters missing: {', '.join(missing)}")
        try:
            p = {k: float(values[k]) for k in CALIBRATED_PARAMETERS}
            model = cls(p["beta"], p["threshold"], p["reaction_delay_s"],
                        PersonNoise(p["noise"], p["motor_noise_px"], p["delay_sd_s"]),
                        {k: (float(a), float(b)) for k, (a, b) in
                         data.get("intervals", {}).items()},
                        float(data.get("level", 0.95)), dict(data.get("fitted_on", {})),
                        str(data.get("observer", "bayes")), data.get("predictor"))
        except (TypeError, ValueError) as exc:
            raise ObserverFileError(f"{where}: {exc}") from exc
        if model.beta <= 0 or not 0 < model.threshold < 1:
            raise ObserverFileError(f"{where}: β must be positive and the threshold in (0, 1)")
        return model


def calibrated_path(spec: str) -> Path:
    """The file a `calibrated:FILE` observer names: a path, or a shipped observer's name."""
    name = spec.removeprefix(CALIBRATED_PREFIX)
    path = Path(name)
    if path.is_file():
        return path
    shipped = Path(__file__).parent / "observers" / f"{name}.json"
    if shipped.is_file():
        return shipped
    known = sorted(p.stem for p in (Path(__file__).parent / "observers").glob("*.json"))
    raise ObserverFileError(f"{spec}: no such observer file (the shipped ones: "
                            f"{', '.join(known) or 'none'})")


def read_calibrated(spec: str) -> CalibratedObserver:
    """The observer of `calibrated:FILE` (or a bare path), checked."""
    path = calibrated_path(spec)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ObserverFileError(f"{path}: {exc}") from exc
    return CalibratedObserver.from_json(data, str(path))


def observer_label(spec: str) -> str:
    """An observer's name in folders, studies and reports: `calibrated-STEM` for a
    calibrated one."""
    if spec.startswith(CALIBRATED_PREFIX):
        return "calibrated-" + Path(spec.removeprefix(CALIBRATED_PREFIX)).stem
    return spec
