"""A real package: the wheel carries templates/, static/, migrations/, translations/ and
policies/, so a plain (non-editable) install sets up the demo and serves it from an empty
folder.

The fresh virtual environment gets the project only from the wheel; its dependencies come
from the test environment's site-packages through a path file (a path listed there is put
on sys.path without running that folder's own .pth files, so the editable install of this
checkout stays out of reach)."""

from __future__ import annotations

import os
import re
import site
import subprocess
import sys
import venv
from pathlib import Path

import httpx
import pytest

from app.serving import free_port, wait_healthy

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """bin/ of a fresh venv with the wheel built from this checkout installed in it. The
    build warns of nothing: every folder that ships (a method's bundled run, a language's
    catalog) is in pyproject.toml's packages."""
    work = tmp_path_factory.mktemp("wheel")
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                            "--no-build-isolation", "-v", "-w", str(work / "dist"), str(ROOT)],
                           capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr[-3000:]
    absent = re.findall(r"Package '([\w.]+)' is absent", built.stdout + built.stderr)
    assert not absent, f"add to [tool.setuptools] packages: {sorted(set(absent))}"
    wheel = next((work / "dist").glob("legible-*.whl"))
    env_dir = work / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    purelib = subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    Path(purelib, "test-dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
                   check=True, timeout=300)
    return env_dir / "bin"


def test_the_wheel_sets_up_and_serves_the_demo_from_an_empty_folder(installed, tmp_path,
                                                                    demo_run):
    import shutil

    empty = tmp_path / "elsewhere"
    empty.mkdir()
    # The clips the session's demo rendered: the installed demo finds them unchanged (the
    # same policies, now read from the wheel, select the same scenarios) and renders none
    # again; it still loads every policy from the wheel to select them.
    shutil.copytree(demo_run[0] / "clips", empty / "demo" / "clips")
    before = {p.name: p.stat().st_mtime_ns for p in (empty / "demo" / "clips").rglob("*.mp4")}
    env = {k: v for k, v in os.environ.items() if not k.startswith(("LEGIBLE_", "PYTHONPATH"))}
    where = subprocess.run([installed / "python", "-c", "import app, legible, training; "
                            "print(legible.__file__, app.__file__, training.__file__)"],
                           cwd=empty, env=env, capture_output=True, text=True, check=True)
    assert all(str(installed.parent) in p for p in where.stdout.split()), where.stdout
    paper = subprocess.run([installed / "python", "-c", "from study.paper import paper_results; "
                            "print(paper_results().participants)"],
                           cwd=empty, env=env, capture_output=True, text=True)
    assert paper.stdout.strip() == "15", paper.stderr  # the paper's figures ship in the wheel
    german = subprocess.run([installed / "python", "-c", "from app.i18n import translator; "
                             "from contracts.languages import languages; "
                             "print(languages(), translator('de').gettext('Next'))"],
                            cwd=empty, env=env, capture_output=True, text=True)
    assert german.stdout.strip() == "('en', 'de') Weiter", german.stderr  # and the catalogs

    setup = subprocess.run([installed / "legible", "demo", "--no-serve", "--draft", "--data", "demo"],
                           cwd=empty, env=env, capture_output=True, text=True, timeout=900)
    assert setup.returncode == 0, setup.stderr[-2000:]
    assert "participant: http://127.0.0.1:8000/s/demo" in setup.stdout
    clips = empty / "demo" / "clips"
    assert len(list((clips / "demo").glob("*.mp4"))) == 27  # the bundled policies' clips
    assert {p.name: p.stat().st_mtime_ns for p in clips.rglob("*.mp4")} == before

    port = free_port()
    serve_env = env | {"LEGIBLE_DATABASE_URL": f"sqlite:///{empty / 'demo' / 'demo.db'}",
                       "LEGIBLE_CLIPS_DIR": str(clips), "LEGIBLE_DATA_DIR": str(empty / "demo")}
    server = subprocess.Popen([installed / "legible", "serve", "--port", str(port)], cwd=empty,
                              env=serve_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
    try:
        base = f"http://127.0.0.1:{port}"
        wait_healthy(base, server)
        welcome = httpx.get(f"{base}/s/demo")
        assert welcome.status_code == 200 and "consent" in welcome.text.lower()
        css = httpx.get(f"{base}/static/study.css")
        assert css.status_code == 200 and "text/css" in css.headers["content-type"]
        assert httpx.get(f"{base}/admin/login").status_code == 200  # the admin templates
    finally:
        server.terminate()
        server.wait(timeout=30)
    assert not (empty / "legible.db").exists() and not (empty / "secret_key").exists()
