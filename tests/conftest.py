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

#: Fixtures that render clips, and the worker group of the tests that use them.
RENDERING_FIXTURES = {"demo_run": "demo", "clip_set": "clip_set"}


def pytest_collection_modifyitems(items):
    """`make test` runs two pytest-xdist workers (--dist loadgroup): the tests on one
    rendered clip set share a worker, so the rendering (two minutes for the demo's) happens
    once, not once per worker."""
    for item in items:
        names = getattr(item, "fixturenames", ())
        for fixture, group in RENDERING_FIXTURES.items():
            if fixture in names:
                item.add_marker(pytest.mark.xdist_group(group))
                break


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory):
    """`legible demo --no-serve` run once for the session: (data folder, its output). The
    demo renders 30 clips from the bundled policies (about 2 min); the tests that need a
    rendered demo share this one."""
    from click.testing import CliRunner

    from legible.cli import main

    data = tmp_path_factory.mktemp("demo") / "demo"
    result = CliRunner().invoke(main, ["demo", "--no-serve", "--data", str(data)])
    assert result.exit_code == 0, result.output
    return data, result.output
