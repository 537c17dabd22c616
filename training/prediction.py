"""The slot through which a motion predictor feeds the environment.

The observation carries the predictor's encoder state (o^senc, 2 layers × 8 = 16 values) and
TrajDist needs its K = 20 predicted end-effector positions. The environment calls
`predict` once per control step for all of its copies together, with the last H = 10
tool-tip positions of each (history shorter than H padded with the first position).

Until a trained predictor is plugged in (the learning code passes a `MotionPredictor`),
`ConstantVelocityPredictor` fills the slot: an all-zero encoder state, as the observation
contract asks, and predictions that continue the last displacement, which keeps TrajDist
meaningful (it then rewards heading away from the other goals).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray


class Predictor(Protocol):
    """What the environment needs of a motion predictor."""

    def predict(self, history: NDArray[np.float64], positions: bool = True
                ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """history (B, H, 3) → (encoder state (B, E), predicted positions (B, K, 3)); the
        positions (the decoder's work, most of the cost) only when asked for, else None."""
        ...


class ConstantVelocityPredictor:
    """Zero encoder state; the next K positions extrapolate the last step's displacement."""

    def __init__(self, horizon: int = 20, state_dim: int = 16):
        self.horizon = horizon
        self.state_dim = state_dim

    def predict(self, history: NDArray[np.float64], positions: bool = True
                ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        if not positions:
            return np.zeros((len(history), self.state_dim)), None
        last = history[:, -1]
        step = history[:, -1] - history[:, -2]
        k = np.arange(1, self.horizon + 1)[None, :, None]
        predicted = last[:, None, :] + k * step[:, None, :]
        return np.zeros((len(history), self.state_dim)), predicted
