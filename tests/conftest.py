"""Shared fixtures. Off-screen rendering defaults to EGL (Mesa on the CPU here)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# One compute thread per process: `make test` already runs one pytest worker per core, and
# torch's OpenMP threads, two per worker, spun against each other and against the servers
# and renderers the tests start (the predictor's 13 s test took 145 s in the suite). The
# processes the tests start (`legible train`, uvicorn, ffmpeg's callers) inherit it.
for _threads in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_threads, "1")

import pytest  # noqa: E402
from server_fixtures import clips_root, database_url, live, settings, study_id  # noqa: E402,F401

#: The costly module and session fixtures (a rendered clip set, a sweep, a trained run, a
#: test set's tracks), and the worker group of the tests that use them.
SHARED_FIXTURES = {"demo_run": "demo", "clip_set": "clip_set", "sweep": "sweep",
                   "track_root": "calibration_tracks", "study_clips": "calibration_study",
                   "legibility": "policy_legibility", "trajdist_run": "trajdist_run"}


def pytest_collection_modifyitems(items):
    """`make test` runs one pytest-xdist worker per core (--dist loadgroup), and each worker
    has fixtures of its own: the tests of one costly fixture share a worker, so it is built
    once, not once per worker (the tiny sweep took 43 s on each)."""
    for item in items:
        names = getattr(item, "fixturenames", ())
        for fixture, group in SHARED_FIXTURES.items():
            if fixture in names:
                item.add_marker(pytest.mark.xdist_group(group))
                break


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory):
    """`legible demo --no-serve --draft` run once for the session: (data folder, its
    output). The demo renders 30 clips from the bundled policies; the tests that need a
    rendered demo share this one. Drafts: what the tests ask of the demo does not depend on
    the clips' size, and the default render settings have tests of their own
    (tests/test_clips.py)."""
    from click.testing import CliRunner

    from legible.cli import main

    data = tmp_path_factory.mktemp("demo") / "demo"
    result = CliRunner().invoke(main, ["demo", "--no-serve", "--draft", "--data", str(data)])
    assert result.exit_code == 0, result.output
    return data, result.output
