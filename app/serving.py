"""Running the server under uvicorn with the study's privacy settings.

- The access log shows paths without their query string: the participant link carries
  recruitment IDs (`?PROLIFIC_PID=...`), which must not outlive a withdrawal in a log file.
- Forwarded headers (X-Forwarded-For / -Proto) are believed only from the proxies in
  `LEGIBLE_TRUSTED_PROXIES` (uvicorn's own default trusts loopback, so anyone on the machine
  could name any client address).
"""

from __future__ import annotations

import copy
import logging
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import IO

from app.config import Settings


class NoQueryString(logging.Filter):
    """Cuts the query string off the path of uvicorn's access-log records."""

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args
        if isinstance(args, tuple) and len(args) >= 3 and isinstance(args[2], str):
            record.args = (*args[:2], args[2].split("?", 1)[0], *args[3:])
        return True


def log_config() -> dict:
    """uvicorn's logging configuration with `NoQueryString` on the access log (a dict, so
    that every worker process applies it too)."""
    from uvicorn.config import LOGGING_CONFIG

    config = copy.deepcopy(LOGGING_CONFIG)
    config.setdefault("filters", {})["no_query"] = {"()": f"{__name__}.NoQueryString"}
    config["handlers"]["access"]["filters"] = ["no_query"]
    return config


class PortTaken(RuntimeError):
    """The address to serve on is in use (the message says how to choose another)."""


def check_port(host: str, port: int) -> None:
    """Refuse a port something already listens on, before any slow work and with a hint;
    uvicorn itself would say only "address already in use", after the demo had printed
    addresses that point at whatever holds the port."""
    with socket.socket() as probe:
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise PortTaken(f"{host}:{port} is in use (another `legible serve` or demo?): "
                            f"choose another port with --port {port + 1}") from exc


def serve(settings: Settings, host: str, port: int, workers: int = 1) -> None:
    import uvicorn

    trusted = settings.trusted_proxies.strip()
    uvicorn.run("app.asgi:app", host=host, port=port, workers=workers, log_level="info",
                log_config=log_config(), proxy_headers=bool(trusted),
                forwarded_allow_ips=trusted or "")


# -- a server in a child process (reproduce, the benchmarks, the tests) ------------------------
class ServerDidNotStart(RuntimeError):
    """The child server exited, or did not answer its health check in time."""


def free_port(host: str = "127.0.0.1") -> int:
    """A port nothing listens on now (the OS's choice)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def wait_healthy(url: str, proc: subprocess.Popen | None = None, timeout_s: float = 30.0,
                 pause_s: float = 0.1) -> None:
    """Return once `url`/api/health answers 200; raise if `proc` exits first or time runs
    out. Every try that is not a 200 (no answer, or an error status) waits `pause_s`."""
    import httpx

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise ServerDidNotStart(f"the server at {url} exited ({proc.returncode})")
        try:
            if httpx.get(f"{url}/api/health", timeout=1).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(pause_s)
    raise ServerDidNotStart(f"the server at {url} did not answer in {timeout_s:.0f} s")


@contextmanager
def child_server(env: Mapping[str, str], workers: int = 1, log: IO | None = None,
                 timeout_s: float = 30.0) -> Iterator[str]:
    """The study server (uvicorn, `app.asgi:app`) on a free loopback port for the length of
    the block, configured by the LEGIBLE_* variables in `env` (on top of this process's);
    yields its base URL once it is healthy, and stops it afterwards."""
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "app.asgi:app", "--host",
                             "127.0.0.1", "--port", str(port), "--workers", str(workers),
                             "--log-level", "warning"], env={**os.environ, **env},
                            stdout=log, stderr=log)
    try:
        wait_healthy(url, proc, timeout_s)
        yield url
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
