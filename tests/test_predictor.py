"""The GRU seq2seq motion predictor."""

import dataclasses

import numpy as np
import pytest
import torch

from training.config import PredictorConfig
from training.predictor import MotionPredictor, cut_windows, pad_history
from training.train_config import PredictorTrainingConfig


def lines_and_arcs(n: int, length: int = 60, seed: int = 0) -> list[np.ndarray]:
    """Tool-tip-like paths: straight lines and circular arcs at 1–3 cm per step."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        start = rng.uniform([1.0, 0.4, 0.4], [1.5, 1.1, 0.9])
        speed = rng.uniform(0.01, 0.03)
        t = np.arange(length)[:, None]
        if k % 2 == 0:
            d = rng.normal(size=3)
            out.append(start + speed * t * d / np.linalg.norm(d))
        else:
            r = rng.uniform(0.2, 0.4)
            phi = speed / r * t[:, 0]
            out.append(start + r * np.column_stack([np.cos(phi) - 1, np.sin(phi), 0 * phi]))
    return out


def test_history_is_padded_with_the_first_position():
    path = np.arange(12, dtype=float).reshape(4, 3)
    np.testing.assert_array_equal(pad_history(path, 1, 3), path[[0, 0, 1]])
    np.testing.assert_array_equal(pad_history(path, 3, 3), path[1:4])


def test_windows_take_only_complete_futures():
    path = np.arange(30, dtype=float).reshape(10, 3)
    hist, fut = cut_windows([path], history_len=3, horizon=4)
    assert hist.shape == (6, 3, 3) and fut.shape == (6, 4, 3)  # t = 0 .. 5
    np.testing.assert_array_equal(hist[0], path[[0, 0, 0]])
    np.testing.assert_array_equal(hist[5], path[3:6])
    np.testing.assert_array_equal(fut[5], path[6:10])
    np.testing.assert_array_equal(hist[2], pad_history(path, 2, 3))


def test_overfits_lines_and_arcs_and_extrapolates_a_line():
    paths = lines_and_arcs(8, length=50)
    predictor = MotionPredictor(PredictorConfig(),
                                PredictorTrainingConfig(val_fraction=0.0, batch_size=128), seed=0)
    hist, fut = cut_windows(paths, 10, 20)
    predictor.normalizer = predictor.normalizer.fit(np.concatenate(paths))
    initial = predictor.loss(hist, fut)["mse"]
    result = predictor.train(paths, np.random.default_rng(0), steps=300)
    assert result["train_loss"] < initial / 10, (initial, result)

    # One of the training set's lines, continued past what it saw: the predictor continues it.
    line = paths[0]
    history, truth = line[20:30], line[30:50]
    _, pred = predictor.predict(history[None])
    err = np.linalg.norm(pred[0] - truth, axis=1)
    travelled = np.linalg.norm(truth - history[-1], axis=1)
    assert err.mean() < 0.15 * travelled.mean(), err
    heading = pred[0, -1] - history[-1]
    assert heading @ (truth[-1] - history[-1]) / np.linalg.norm(heading) / travelled[-1] > 0.99


def test_batched_call_equals_one_call_per_history():
    predictor = MotionPredictor(seed=3)
    histories = np.stack([p[:10] for p in lines_and_arcs(5)])
    state, pred = predictor.predict(histories)
    assert state.shape == (5, 16) and pred.shape == (5, 20, 3)
    for i in range(5):
        s_i, p_i = predictor.predict(histories[i:i + 1])
        np.testing.assert_allclose(s_i[0], state[i], atol=1e-6)
        np.testing.assert_allclose(p_i[0], pred[i], atol=1e-6)
    state_only, none = predictor.predict(histories, positions=False)
    assert none is None
    np.testing.assert_array_equal(state_only, state)


def _torch_forward(predictor: MotionPredictor, history: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The network's own torch forward pass: the specification of `predict`'s numpy one."""
    with torch.no_grad():
        x = torch.as_tensor(predictor.normalizer.apply(history), dtype=torch.float32)
        hidden, decoded = predictor.net(x)
    state = hidden.permute(1, 0, 2).reshape(len(history), -1).numpy()
    return state, predictor.normalizer.invert(decoded.numpy().astype(np.float64))


@pytest.mark.parametrize("weights", ["random", "trained"])
def test_the_numpy_forecast_is_the_torch_networks(weights):
    """`predict` evaluates the torch network's weights in numpy (the env's hot path):
    the same encoder state and forecast as the network's forward pass, to float32
    rounding, on weights far from the initial ones and on trained ones."""
    predictor = MotionPredictor(seed=4)
    paths = lines_and_arcs(12, seed=5)
    if weights == "random":
        with torch.no_grad():
            for parameter in predictor.net.parameters():
                parameter.normal_(0.0, 0.6)
    else:
        predictor.train(paths, np.random.default_rng(0), steps=60)
    histories = np.stack([p[k:k + 10] for p in paths for k in (0, 17, 40)])
    state, forecast = predictor.predict(histories)
    expected_state, expected_forecast = _torch_forward(predictor, histories)
    np.testing.assert_allclose(state, expected_state, atol=1e-5)
    # positions in metres, compared in the network's normalised units
    np.testing.assert_allclose(predictor.normalizer.apply(forecast),
                               predictor.normalizer.apply(expected_forecast), atol=1e-4, rtol=1e-5)
    assert np.abs(expected_state).max() > 0.1  # the comparison is not between zeros


def test_the_forecast_follows_every_change_of_the_weights(tmp_path):
    """The numpy copy of the weights is rebuilt when torch changed them in place (an
    optimiser step, a loaded checkpoint), so a forecast never comes from stale weights."""
    predictor = MotionPredictor(seed=2)
    paths = lines_and_arcs(10, seed=1)
    h = np.stack([p[5:15] for p in paths])
    before = predictor.predict(h)[0]
    predictor.train(paths, np.random.default_rng(0), steps=15)
    after = predictor.predict(h)[0]
    assert not np.allclose(before, after)
    np.testing.assert_allclose(after, _torch_forward(predictor, h)[0], atol=1e-5)
    other = MotionPredictor(seed=9)
    other.predict(h)
    other.load_state_dict(predictor.state_dict())
    np.testing.assert_array_equal(other.predict(h)[0], after)


def test_save_load_round_trip_and_mismatch(tmp_path):
    predictor = MotionPredictor(seed=1)
    predictor.train(lines_and_arcs(10), np.random.default_rng(0), steps=20)
    predictor.save(tmp_path / "p.pt")
    again = MotionPredictor.load(tmp_path / "p.pt")
    h = np.stack([p[:10] for p in lines_and_arcs(3, seed=9)])
    for a, b in zip(predictor.predict(h), again.predict(h)):
        np.testing.assert_array_equal(a, b)
    other = MotionPredictor(dataclasses.replace(PredictorConfig(), units=4))
    with pytest.raises(ValueError, match="checkpoint was made with"):
        other.load_state_dict(predictor.state_dict())


def test_reports_validation_loss_and_the_papers_l2():
    result = MotionPredictor(seed=0).train(lines_and_arcs(20), np.random.default_rng(1), steps=50)
    assert set(result) == {"train_loss", "val_loss", "val_l2"}
    assert all(np.isfinite(v) and v > 0 for v in result.values())


def test_a_big_batch_is_forecast_in_blocks_with_the_same_result():
    """More histories than one block: the same states and forecasts as one at a time."""
    from training import predictor as module

    predictor = MotionPredictor(seed=6)
    h = np.stack([p[k:k + 10] for p in lines_and_arcs(30, seed=2) for k in range(0, 40, 4)])
    assert len(h) > 64
    whole = predictor.predict(h)
    block, module.PREDICT_BLOCK = module.PREDICT_BLOCK, 64
    try:
        blocked = predictor.predict(h)
        state_only = predictor.predict(h, positions=False)
    finally:
        module.PREDICT_BLOCK = block
    for a, b in zip(whole, blocked):
        np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_allclose(state_only[0], whole[0], atol=1e-12)
    assert state_only[1] is None
