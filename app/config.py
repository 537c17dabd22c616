"""Server settings: one pydantic Settings object, from `LEGIBLE_*` environment variables.

The secret key derives participants' cookie tokens (the database keeps only their hash,
app/services/participants.py) and keys the client addresses the enrolment limit counts;
in development it is generated once and kept in `<data_dir>/secret_key`, in production it
must be given. Changing it keeps every session working, but a participant can then no
longer be given their cookie again in a new browser.
"""

from __future__ import annotations

import secrets
from functools import lru_cache
from pathlib import Path

from pydantic import model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.services.streaming import StreamPolicy


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="LEGIBLE_", env_file=None)

    database_url: str = "sqlite:///./legible.db"
    clips_dir: Path = Path("clips")
    data_dir: Path = Path(".")
    secret_key: str | None = None
    production: bool = False
    #: Cookies only over HTTPS (on by default in production).
    secure_cookies: bool | None = None
    #: An admin session ends this long after login.
    admin_session_hours: float = 8.0
    #: Failed logins per (user name, client address) within the window before each further
    #: try waits: 1 s after the first one over, doubling up to the window's length.
    login_max_failures: int = 5
    login_window_minutes: float = 15.0
    #: Failed logins of one user name from all addresses together within the window before
    #: every further try waits, doubling up to `login_account_max_wait_s` (0: off).
    login_account_max_failures: int = 20
    login_account_max_wait_s: float = 60.0
    #: New participants per client address within the window (0: no limit). A campus or a
    #: household behind one address still fits; a script creating sessions does not.
    enrol_max_per_client: int = 30
    enrol_window_minutes: float = 10.0
    #: Largest request bodies (bytes), refused with 413 before they are read: a stroke (its
    #: JSON, up to 5,000 points) and any other request (the forms).
    max_stroke_bytes: int = 1_000_000
    max_form_bytes: int = 65_536
    #: Proxies whose X-Forwarded-For / -Proto is believed (comma-separated addresses, "*"
    #: for any). Default none: the client address is the connection's, so nobody can pin
    #: their failed logins or enrolments on someone else by sending the header.
    trusted_proxies: str = ""
    #: Videos stream no faster than they play (app/services/streaming.py): the file's head
    #: (bytes) at once, then up to this many seconds ahead of real-time playback.
    video_head_bytes: int = StreamPolicy.head_bytes
    video_lead_s: float = StreamPolicy.lead_s
    #: Requests in flight (app/limits.py ConcurrencyLimit): per client address at once and
    #: waiting beyond that (then 429), videos apart; per process, the database's requests at
    #: once (fewer than the connection pool's connections and the thread pool's threads).
    client_max_requests: int = 8
    client_max_queued: int = 32
    client_max_videos: int = 8
    max_requests_in_flight: int = 16
    #: Seconds an interrupted view (left by a reload or the back button) still takes the
    #: strokes its page had queued; after that they are refused (409).
    interrupted_grace_s: float = 60.0
    #: Strokes and points one view and one participant may store (409 beyond, with a
    #: message; app/services/flow.py StrokeLimits says why these sizes).
    max_strokes_per_view: int = 60
    max_points_per_view: int = 30_000
    max_strokes_per_participant: int = 1_500
    max_points_per_participant: int = 300_000
    #: Items of a session (practice, clips, Likert blocks) per page of a participant's page.
    admin_items_per_page: int = 12
    #: Rows of the dashboard's participants list per page.
    admin_people_per_page: int = 50
    #: Entries of the audit log per page.
    admin_audit_per_page: int = 100

    @model_validator(mode="after")
    def _secret(self) -> Settings:
        if self.production and not self.secret_key:
            raise ValueError("LEGIBLE_SECRET_KEY is required when LEGIBLE_PRODUCTION is set")
        from app.db import POOL_SIZE, RESERVED_CONNECTIONS

        if not 1 <= self.max_requests_in_flight <= POOL_SIZE - RESERVED_CONNECTIONS:
            raise ValueError(f"LEGIBLE_MAX_REQUESTS_IN_FLIGHT must be 1 to "
                             f"{POOL_SIZE - RESERVED_CONNECTIONS} (the connection pool holds "
                             f"{POOL_SIZE}, {RESERVED_CONNECTIONS} kept for the stroke writer "
                             "and video look-ups)")
        return self

    def ensure_secret_key(self) -> str:
        """The secret key; in development, generated once into `<data_dir>/secret_key`. Only
        the server asks for it, so a command such as `legible export` creates no file."""
        if self.secret_key:
            return self.secret_key
        path = self.data_dir / "secret_key"
        if path.exists():
            self.secret_key = path.read_text().strip()
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.secret_key = secrets.token_urlsafe(32)
            path.write_text(self.secret_key)
            path.chmod(0o600)
        return self.secret_key

    def simulation_token(self, study_name: str) -> str:
        """The study's simulation token under this server's key (the bots' channel,
        app/services/participants.py)."""
        from app.services.participants import simulation_token

        return simulation_token(self.ensure_secret_key(), study_name)

    @property
    def stroke_limits(self):
        from app.services.flow import StrokeLimits

        return StrokeLimits(self.interrupted_grace_s, self.max_strokes_per_view,
                            self.max_points_per_view, self.max_strokes_per_participant,
                            self.max_points_per_participant)

    @property
    def stream_policy(self) -> StreamPolicy:
        return StreamPolicy(self.video_head_bytes, self.video_lead_s)

    @property
    def cookies_secure(self) -> bool:
        return self.production if self.secure_cookies is None else self.secure_cookies


@lru_cache
def get_settings() -> Settings:
    return Settings()
