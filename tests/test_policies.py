"""The bundled policies (policies/, docs/results.md, "The bundled policies"): they load, are what the demo
renders, and reach the goal on scenarios they were not trained on. The results page's figures are
1,000-episode `legible evaluate` runs; here 300 fresh episodes per method keep CI short and
the bounds outside the noise: a policy that collides in 2.3 % of episodes (the bundled
TrajDist, over 3,000) shows 6 or more collisions in 100 about one time in 30, so 100 could
not tell it from one at 5 %; in 300 the 5 % bound is three standard errors above it."""

import pytest

from contracts.methods import default_methods
from legible.demo import demo_sources
from legible.policies import BUNDLED
from training.evaluate import evaluate
from training.policy import TrainedPolicy
from training.run_dir import run_identity

METHODS = default_methods()


@pytest.mark.parametrize("method", METHODS)
def test_a_bundled_policy_reaches_the_goal(method):
    policy = TrainedPolicy(BUNDLED / method)
    assert policy.method == method and policy.train_config.base == "scripted"
    summary, rows = evaluate(policy, policy.config, episodes=300, seed=2024)
    assert summary["success_rate"] >= 0.9, summary
    assert summary["collision_rate"] <= 0.05, summary


def test_the_demo_renders_from_the_bundled_policies():
    sources = demo_sources()
    assert [s.method for s in sources] == list(METHODS)
    assert all(s.identity == run_identity(BUNDLED / s.method) for s in sources)
    # a planner joins by name, with no run of its own
    four = demo_sources((*METHODS, "dragan"))
    assert [s.method for s in four] == [*METHODS, "dragan"]
    assert four[-1].identity.startswith("planner:dragan:")


def test_a_demo_folder_keeps_the_methods_it_was_set_up_with(demo_run):
    """`legible demo --methods ...,dragan` on a folder set up for three: refused before
    anything is rendered or changed, saying what the folder holds."""
    from click.testing import CliRunner

    from legible.cli import main

    data, _ = demo_run
    before = sorted(p.name for p in (data / "clips" / "demo").iterdir())
    r = CliRunner().invoke(main, ["demo", "--no-serve", "--data", str(data), "--methods",
                                  "fastapp,effdist,trajdist,dragan"])
    assert r.exit_code == 1
    assert "holds a demo of fastapp, effdist, trajdist; for fastapp, effdist, trajdist, " \
           "dragan give another --data" in r.output
    assert sorted(p.name for p in (data / "clips" / "demo").iterdir()) == before


@pytest.fixture(scope="module")
def legibility():
    """Every bundled policy and the scripted reach on the same held-out seeded test set
    (the first 10 successes per category, as `legible render` selects them), watched by the
    Bayes observer with no reaction delay (benchmarks/legibility.py, at a tenth the size)."""
    import pandas as pd

    from study.analysis.legibility import episode_track, observer_measures
    from study.config import ObserverConfig
    from training.config import EnvConfig
    from training.sources import Source, scripted_source, select

    env = EnvConfig()
    sources = [scripted_source(seed=1)]
    sources += [Source(m, m, lambda m=m: TrainedPolicy(BUNDLED / m)) for m in METHODS]
    frames = []
    for source in sources:
        episodes, _ = select(source, env, seed=2027, per_category=10)
        tracks = [episode_track(e, source.method, env.physics.control_period) for e in episodes]
        frames.append(observer_measures(tracks, "bayes", ObserverConfig(reaction_delay_s=0.0)))
    return pd.concat(frames).groupby("method")[["path_ratio", "trajectory_ratio",
                                               "time_ratio"]].mean()


@pytest.mark.parametrize("method", ["effdist", "trajdist"])
def test_the_legible_policies_bend_their_paths_and_read_earlier(legibility, method):
    """The paper's ordering (docs/results.md, "The bundled policies", has the full-size figures): longer
    paths than FastApp's (and well beyond the scripted reach's), more of the path left when
    the observer settles, less of the time gone."""
    fast, legible = legibility.loc["fastapp"], legibility.loc[method]
    base = legibility.loc["scripted"]
    assert legible.path_ratio > fast.path_ratio, legibility
    assert legible.path_ratio > 1.2 * base.path_ratio, legibility
    assert legible.trajectory_ratio > fast.trajectory_ratio + 0.05, legibility
    assert legible.time_ratio < fast.time_ratio, legibility


def test_fastapp_stays_the_functional_reach(legibility):
    """FastApp is the baseline motion: as (il)legible as the scripted reach it bends (its
    path is longer, docs/results.md, "The bundled policies", says why; legibility is what must not move)."""
    fast, base = legibility.loc["fastapp"], legibility.loc["scripted"]
    assert abs(fast.trajectory_ratio - base.trajectory_ratio) < 0.08, legibility
