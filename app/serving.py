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
    import socket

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
