"""The bundled policies (policies/, README "Bundled policies"): they load, are what the demo
renders, and reach the goal on scenarios they were not trained on. The README's figures are
1,000-episode `legible evaluate` runs; here 100 fresh episodes per method keep CI short."""

import pytest

from app.demo import BUNDLED, METHODS, demo_sources
from training.evaluate import evaluate
from training.policy import TrainedPolicy


@pytest.mark.parametrize("method", METHODS)
def test_a_bundled_policy_reaches_the_goal(method):
    policy = TrainedPolicy(BUNDLED / method)
    assert policy.method == method and policy.train_config.base == "scripted"
    summary, rows = evaluate(policy, policy.config, episodes=100, seed=2024)
    assert summary["success_rate"] >= 0.9, summary
    assert summary["collision_rate"] <= 0.05, summary


def test_the_demo_renders_from_the_bundled_policies():
    sources = demo_sources()
    assert [s.method for s in sources] == list(METHODS)
    assert all(s.identity.startswith(f"run:bundled:{s.method}:") for s in sources)
