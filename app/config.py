"""Server settings: one pydantic Settings object, from `LEGIBLE_*` environment variables.

The secret key signs nothing a participant could forge on its own (participant identity is
a random token looked up in the database) but keys admin sessions and CSRF tokens; in
development it is generated once and kept in `<data_dir>/secret_key`, in production it must
be given.
"""

from __future__ import annotations

import secrets
from functools import lru_cache
from pathlib import Path

from pydantic import model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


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
    #: Failed logins (per user name, and per client address) allowed within the window.
    login_max_failures: int = 5
    login_window_minutes: float = 15.0

    @model_validator(mode="after")
    def _secret(self) -> Settings:
        if self.secret_key:
            return self
        if self.production:
            raise ValueError("LEGIBLE_SECRET_KEY is required when LEGIBLE_PRODUCTION is set")
        path = self.data_dir / "secret_key"
        if path.exists():
            self.secret_key = path.read_text().strip()
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.secret_key = secrets.token_urlsafe(32)
            path.write_text(self.secret_key)
            path.chmod(0o600)
        return self

    @property
    def cookies_secure(self) -> bool:
        return self.production if self.secure_cookies is None else self.secure_cookies


@lru_cache
def get_settings() -> Settings:
    return Settings()
