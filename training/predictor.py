"""The GRU seq2seq motion predictor (paper §III-D): the last H tool-tip positions in, the next K out.

The encoder's final hidden state (layers × units = 16 values) is the "intent" that the policy
observes (o^senc); the decoder's K positions are what TrajDist scores. Positions are z-scored
with a mean and standard deviation fitted on the training buffer and saved with the weights,
so a loaded predictor sees the same numbers it was trained on.

The decoder predicts how each next displacement differs from the previous one (a change of
velocity): a decoder that outputs zero continues the last step in a straight line, so the
8-unit network spends its capacity on the curvature and the braking, not on re-learning
motion at constant velocity.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from numpy.typing import NDArray
from scipy.special import expit
from torch import nn

from training.config import PredictorConfig
from training.train_config import PredictorTrainingConfig


class Seq2Seq(nn.Module):
    """Encoder GRU over the history; decoder GRU rolled out for `horizon` steps from its state."""

    def __init__(self, config: PredictorConfig):
        super().__init__()
        self.config = config
        self.encoder = nn.GRU(3, config.units, config.layers, batch_first=True)
        self.decoder = nn.GRU(3, config.units, config.layers, batch_first=True)
        self.head = nn.Linear(config.units, 3)
        # Start as a constant-velocity extrapolator (see decode) and learn the corrections.
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def encode(self, history: torch.Tensor) -> torch.Tensor:
        """history (B, H, 3), normalised → hidden state (layers, B, units)."""
        _, hidden = self.encoder(history)
        return hidden

    def decode(self, history: torch.Tensor, hidden: torch.Tensor) -> torch.Tensor:
        """Roll the decoder out from the last position; returns (B, K, 3), normalised."""
        position = history[:, -1:]
        step = history[:, -1:] - history[:, -2:-1]
        out = []
        for _ in range(self.config.horizon):
            y, hidden = self.decoder(step, hidden)
            step = step + self.head(y)
            position = position + step
            out.append(position)
        return torch.cat(out, dim=1)

    def forward(self, history: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        hidden = self.encode(history)
        return hidden, self.decode(history, hidden)


class _Layer(NamedTuple):
    """One GRU layer's weights for numpy, transposed and contiguous so that matmul takes
    BLAS's fast path."""

    w_ih_t: NDArray[np.float64]
    w_hh_t: NDArray[np.float64]
    b_ih: NDArray[np.float64]
    b_hh: NDArray[np.float64]


def _array(tensor: torch.Tensor, transpose: bool = False) -> NDArray[np.float64]:
    """A weight as float64 numpy (a copy: it never changes under the numpy path's feet)."""
    value = tensor.detach().numpy().astype(np.float64)
    return np.ascontiguousarray(value.T) if transpose else value


def _gru_layers(gru: nn.GRU) -> list[_Layer]:
    """A torch GRU's layers as numpy arrays."""
    return [_Layer(_array(getattr(gru, f"weight_ih_l{k}"), transpose=True),
                   _array(getattr(gru, f"weight_hh_l{k}"), transpose=True),
                   _array(getattr(gru, f"bias_ih_l{k}")), _array(getattr(gru, f"bias_hh_l{k}")))
            for k in range(gru.num_layers)]


def _gru_cell(gi: NDArray[np.float64], h: NDArray[np.float64], layer: _Layer
              ) -> NDArray[np.float64]:
    """One GRU step from precomputed input gates gi = W_ih x + b_ih, in torch's equations
    and gate order (r, z, n; torch.nn.GRU's documentation)."""
    gh = h @ layer.w_hh_t + layer.b_hh
    units = h.shape[-1]
    rz = expit(gi[:, :2 * units] + gh[:, :2 * units])
    n = np.tanh(gi[:, 2 * units:] + rz[:, :units] * gh[:, 2 * units:])
    return n + rz[:, units:] * (h - n)


@dataclass(frozen=True)
class InferenceNet:
    """`Seq2Seq`'s forward pass in numpy (float64), read off its weights.

    The torch modules stay the one place the network is defined and trained; this is only
    their evaluation on the env's hot path: every control step on a (32, 10, 3) batch,
    where each torch GRU call costs ~0.1 ms of dispatch for a few thousand flops (docs/architecture.md,
    "Training's hot path"). It agrees with `Seq2Seq.forward` to float32 rounding
    (tests/test_predictor.py holds it to 1e-5 on trained and random weights)."""

    encoder: list[_Layer]
    decoder: list[_Layer]
    head_weight_t: NDArray[np.float64]
    head_bias: NDArray[np.float64]
    horizon: int

    @classmethod
    def of(cls, net: Seq2Seq) -> InferenceNet:
        return cls(_gru_layers(net.encoder), _gru_layers(net.decoder),
                   _array(net.head.weight, transpose=True), _array(net.head.bias),
                   net.config.horizon)

    def encode(self, history: NDArray[np.float64]) -> NDArray[np.float64]:
        """history (B, H, 3), normalised → hidden state (layers, B, units)."""
        sequence, last = history, []
        for layer in self.encoder:
            gates = sequence @ layer.w_ih_t + layer.b_ih  # all time steps' input gates
            h = np.zeros((len(history), layer.w_hh_t.shape[0]))
            outputs = []
            for t in range(sequence.shape[1]):
                h = _gru_cell(gates[:, t], h, layer)
                outputs.append(h)
            sequence = np.stack(outputs, axis=1)
            last.append(h)
        return np.stack(last)

    def decode(self, history: NDArray[np.float64], hidden: NDArray[np.float64]
               ) -> NDArray[np.float64]:
        """`Seq2Seq.decode`: (B, K, 3) normalised positions from the encoder's state."""
        position = history[:, -1]
        step = history[:, -1] - history[:, -2]
        state = list(hidden)
        out = []
        for _ in range(self.horizon):
            y = step
            for k, layer in enumerate(self.decoder):
                state[k] = y = _gru_cell(y @ layer.w_ih_t + layer.b_ih, state[k], layer)
            step = step + y @ self.head_weight_t + self.head_bias
            position = position + step
            out.append(position)
        return np.stack(out, axis=1)


@dataclass
class Normalizer:
    """Z-score of positions, one mean and SD per axis, fitted on the training buffer."""

    mean: NDArray[np.float64]
    std: NDArray[np.float64]

    @classmethod
    def fit(cls, positions: NDArray[np.float64]) -> Normalizer:
        flat = positions.reshape(-1, 3)
        return cls(flat.mean(0), np.maximum(flat.std(0), 1e-6))

    @classmethod
    def identity(cls) -> Normalizer:
        return cls(np.zeros(3), np.ones(3))

    def apply(self, x: NDArray) -> NDArray:
        return (x - self.mean) / self.std

    def invert(self, z: NDArray) -> NDArray:
        return z * self.std + self.mean


def pad_history(positions: NDArray[np.float64], t: int, length: int) -> NDArray[np.float64]:
    """The `length` positions ending at index t, padded at the front with positions[0]."""
    start = t - length + 1
    if start >= 0:
        return positions[start:t + 1]
    return np.concatenate([np.repeat(positions[:1], -start, axis=0), positions[:t + 1]])


def cut_windows(trajectories: Sequence[NDArray[np.float64]], history_len: int, horizon: int
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """All (history, future) pairs of the trajectories whose future is complete.

    A window at index t takes positions up to t (padded with the first) and the `horizon`
    positions after it; the last `horizon` indices of an episode have no full future and are
    not used (padding the future would teach the predictor that arms stop dead at the end).
    """
    hist, fut = [], []
    for traj in trajectories:
        n = len(traj) - horizon
        if n <= 0:
            continue
        padded = np.concatenate([np.repeat(traj[:1], history_len - 1, axis=0), traj])
        idx = np.arange(n)[:, None]
        hist.append(padded[idx + np.arange(history_len)])
        fut.append(traj[idx + 1 + np.arange(horizon)])
    if not hist:
        return np.zeros((0, history_len, 3)), np.zeros((0, horizon, 3))
    return np.concatenate(hist), np.concatenate(fut)


#: Histories `MotionPredictor.predict` evaluates at once.
PREDICT_BLOCK = 4096


class MotionPredictor:
    """A trained (or training) seq2seq with its normaliser; the env's `Predictor`."""

    def __init__(self, config: PredictorConfig | None = None,
                 training: PredictorTrainingConfig | None = None, seed: int = 0):
        self.config = config or PredictorConfig()
        self.training = training or PredictorTrainingConfig()
        torch.manual_seed(seed)
        self.net = Seq2Seq(self.config)
        self.normalizer = Normalizer.identity()
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=self.training.lr)
        self._inference: tuple[tuple, InferenceNet] | None = None

    def predict(self, history: NDArray[np.float64], positions: bool = True
                ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """history (B, H, 3) → encoder state (B, layers·units) and, when asked, positions
        (B, K, 3): one call for every environment of a batch. The decoder is 6x the
        encoder's cost, so rewards that do not look at predictions skip it.

        It runs the network's weights through `InferenceNet` (numpy), not through torch:
        the env calls it every control step on a (32, 10, 3) batch, where each torch GRU
        call costs ~0.1 ms of dispatch for a few thousand flops (docs/architecture.md,
        "Training's hot path"). A big batch goes through in blocks of `PREDICT_BLOCK`, whose
        arrays stay in the cache (100,000 histories at once took 3x as long)."""
        if len(history) > PREDICT_BLOCK:
            parts = [self.predict(history[k:k + PREDICT_BLOCK], positions)
                     for k in range(0, len(history), PREDICT_BLOCK)]
            forecasts = [f for _, f in parts if f is not None]
            return (np.concatenate([s for s, _ in parts]),
                    np.concatenate(forecasts) if positions else None)
        net = self._inference_net()
        x = self.normalizer.apply(history)
        hidden = net.encode(x)
        state = hidden.transpose(1, 0, 2).reshape(len(history), -1)
        if not positions:
            return state, None
        return state, self.normalizer.invert(net.decode(x, hidden))

    def _inference_net(self) -> InferenceNet:
        """The numpy copy of the current weights, rebuilt whenever a parameter changed:
        torch counts every in-place change of a tensor (an optimiser step, a loaded
        checkpoint) in its version, so the copy can never lag behind the network."""
        key = tuple((id(p), p._version) for p in self.net.parameters())
        if self._inference is None or self._inference[0] != key:
            self._inference = (key, InferenceNet.of(self.net))
        return self._inference[1]

    def train(self, trajectories: Sequence[NDArray[np.float64]], rng: np.random.Generator,
              steps: int | None = None) -> dict[str, float]:
        """Fit on the buffer (a list of (T, 3) tool-tip paths); returns train and validation
        loss (MSE on normalised positions) and the paper's variant (mean L2 norm, metres)."""
        cfg, schedule = self.config, self.training
        order = rng.permutation(len(trajectories))
        n_val = min(round(schedule.val_fraction * len(trajectories)), len(trajectories) - 1)
        val = [trajectories[i] for i in order[:n_val]]
        train = [trajectories[i] for i in order[n_val:]]
        xt, yt = cut_windows(train, cfg.history_len, cfg.horizon)
        if len(xt) == 0:
            raise ValueError(f"the buffer holds no trajectory longer than {cfg.horizon} steps")
        if len(xt) > schedule.max_windows:
            keep = rng.choice(len(xt), schedule.max_windows, replace=False)
            xt, yt = xt[keep], yt[keep]
        self.normalizer = Normalizer.fit(np.concatenate(train))
        xt_n = torch.as_tensor(self.normalizer.apply(xt), dtype=torch.float32)
        yt_n = torch.as_tensor(self.normalizer.apply(yt), dtype=torch.float32)
        loss_fn = nn.MSELoss()
        self.net.train()
        for _ in range(steps if steps is not None else schedule.steps):
            batch = torch.as_tensor(rng.integers(0, len(xt_n), schedule.batch_size))
            _, pred = self.net(xt_n[batch])
            loss = loss_fn(pred, yt_n[batch])
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        self.net.eval()
        result = {"train_loss": self.loss(xt, yt)["mse"]}
        xv, yv = cut_windows(val, cfg.history_len, cfg.horizon)
        scores = self.loss(xv, yv) if len(xv) else {"mse": float("nan"), "l2": float("nan")}
        result.update(val_loss=scores["mse"], val_l2=scores["l2"])
        return result

    @torch.no_grad()
    def loss(self, history: NDArray, future: NDArray) -> dict[str, float]:
        """MSE on normalised positions and the paper's mean L2 error in metres, of the
        torch network that training minimises (on a whole buffer at once, where torch's
        kernels are faster than the per-step numpy path)."""
        x = torch.as_tensor(self.normalizer.apply(history), dtype=torch.float32)
        pred = self.normalizer.invert(self.net(x)[1].numpy().astype(np.float64))
        z = self.normalizer.apply(pred) - self.normalizer.apply(future)
        return {"mse": float(np.mean(z ** 2)),
                "l2": float(np.linalg.norm(pred - future, axis=-1).mean())}

    def state_dict(self) -> dict:
        return {"config": dataclasses.asdict(self.config), "net": self.net.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "mean": self.normalizer.mean.tolist(), "std": self.normalizer.std.tolist()}

    def load_state_dict(self, state: dict) -> None:
        if state["config"] != dataclasses.asdict(self.config):
            raise ValueError(f"predictor checkpoint was made with {state['config']}, "
                             f"not {dataclasses.asdict(self.config)}")
        self.net.load_state_dict(state["net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.normalizer = Normalizer(np.array(state["mean"]), np.array(state["std"]))
        self.net.eval()

    def save(self, path: Path) -> None:
        torch.save(self.state_dict(), path)

    @classmethod
    def load(cls, path: Path) -> MotionPredictor:
        state = torch.load(path, weights_only=True)
        predictor = cls(PredictorConfig(**state["config"]))
        predictor.load_state_dict(state)
        return predictor
