"""The analysis side's settings, each default declared once: the machine observers, the
bots that play participants, and the power planner. Plain dataclasses (no numpy, pandas or
scipy), so the command line builds its --help defaults from them without loading the
analysis."""

from __future__ import annotations

from dataclasses import dataclass, field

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


#: How long a simulated participant takes to act on what it sees (s): slower than the
#: observers' default, which measures the motion rather than a person.
BOT_REACTION_DELAY_S = 0.6


@dataclass(frozen=True)
class BotConfig:
    #: Observers the bots play, dealt out in turn (bot k plays observers[k % len]).
    observers: tuple[str, ...] = ("bayes",)
    observer_config: ObserverConfig = field(
        default_factory=lambda: ObserverConfig(reaction_delay_s=BOT_REACTION_DELAY_S))
    #: Probability that a guess is replaced by a random other goal (a distracted person).
    noise: float = 0.0
    #: SD (px) of where a stroke's circle lands around the goal, and of each point around
    #: the circle: a hand's tremor and aim, so a stroke may miss its ball.
    motor_noise_px: float = 0.0
    #: Share of bots that guess one random goal at a random time on every clip.
    careless: float = 0.0
    #: Share of bots that leave in the middle of a random block and never come back.
    dropout: float = 0.0
    realtime: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.observers:
            raise ValueError("give at least one observer")
        for share in (self.noise, self.careless, self.dropout):
            if not 0.0 <= share <= 1.0:
                raise ValueError(f"shares and probabilities lie in [0, 1], got {share}")
        if self.motor_noise_px < 0:
            raise ValueError("motor noise is an SD in pixels (≥ 0)")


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
