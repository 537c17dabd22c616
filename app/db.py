"""Engine and sessions. SQLite runs in WAL mode with foreign keys on, takes its write lock at
BEGIN (so concurrent assignments serialise instead of failing half-way) and syncs every
commit to disk (`synchronous=FULL`: a stroke the server acknowledged survives a power loss;
NORMAL could lose the last commits; docs/study.md, "Deploying for a real study", gives the
measured cost). A new SQLite file is created readable by its owner only (0600; its WAL files follow its mode).
PostgreSQL is used through psycopg 3 (`postgresql+psycopg://...`, a plain `postgresql://`
URL is mapped)."""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from sqlalchemy import create_engine, event, inspect, make_url
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

from contracts.resources import shipped_folder

MIGRATIONS = shipped_folder("app", "migrations")

#: Connections per engine (per process). The server lets at most
#: Settings.max_requests_in_flight requests use the database at once, and keeps the rest for
#: the stroke writer's thread and the video look-ups, so no request waits for a connection
#: (SQLAlchemy's default of 5 + 10 overflow against 40 threads gave 500s under a burst). Four
#: PostgreSQL workers hold at most 4 × (24 + 4) connections, under its default 100.
POOL_SIZE = 24
RESERVED_CONNECTIONS = 8
POOL_OVERFLOW = 4


def normalise_url(url: str) -> str:
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]
    return url


def _sqlite_pragmas(dbapi_conn, _record) -> None:
    dbapi_conn.isolation_level = None  # we issue BEGIN ourselves (below)
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=FULL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=30000")  # writers queue (BEGIN IMMEDIATE) rather than fail
    cur.close()


def sqlite_file(url: str) -> Path | None:
    """The file a SQLite URL names (None for PostgreSQL, an in-memory or a `file:` URI)."""
    url = normalise_url(url)
    if not url.startswith("sqlite"):
        return None
    database = make_url(url).database
    if not database or database == ":memory:" or database.startswith("file:"):
        return None
    return Path(database)


def _create_private(url: str) -> None:
    """Create a SQLite database file with mode 0600 (SQLite itself would use the umask's,
    0644 as a rule: every user on the machine could read the study's data)."""
    path = sqlite_file(url)
    if path is not None and not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        os.close(os.open(path, os.O_CREAT | os.O_WRONLY, 0o600))


@lru_cache(maxsize=8)
def get_engine(url: str) -> Engine:
    url = normalise_url(url)
    if url.startswith("sqlite"):
        _create_private(url)
        engine = create_engine(url, connect_args={"check_same_thread": False},
                               pool_size=POOL_SIZE, max_overflow=POOL_OVERFLOW)
        event.listen(engine, "connect", _sqlite_pragmas)
        event.listen(engine, "begin", _sqlite_begin)
        return engine
    return create_engine(url, pool_pre_ping=True, pool_size=POOL_SIZE,
                         max_overflow=POOL_OVERFLOW)


#: The execution option of a read-only session (`read_session_factory`).
READ_ONLY = "legible_read_only"


def _sqlite_begin(conn) -> None:
    """A writer's transaction takes the write lock at once (BEGIN IMMEDIATE: two assignments
    that read, then write, queue instead of one failing half-way). A read-only one begins
    DEFERRED, so it reads its WAL snapshot while writers commit, and `query_only` makes a
    write through it fail loudly instead of taking the lock after all."""
    read_only = bool(conn.get_execution_options().get(READ_ONLY))
    conn.exec_driver_sql(f"PRAGMA query_only={int(read_only)}")
    conn.exec_driver_sql("BEGIN" if read_only else "BEGIN IMMEDIATE")


def session_factory(url: str) -> sessionmaker[Session]:
    return sessionmaker(get_engine(url), expire_on_commit=False)


def read_session_factory(url: str) -> sessionmaker[Session]:
    """Sessions that only read (the dashboard's pages and exports): never SQLite's write
    lock, so a slow page or a long export holds up no participant's stroke; on PostgreSQL a
    READ ONLY transaction, so a write through one is refused there too."""
    engine = get_engine(url).execution_options(**{READ_ONLY: True, "postgresql_readonly": True})
    return sessionmaker(engine, expire_on_commit=False)


def alembic_config(url: str):
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", normalise_url(url).replace("%", "%%"))
    return cfg


def upgrade(url: str, revision: str = "head") -> None:
    from alembic import command

    _create_private(url)  # alembic opens its own engine
    command.upgrade(alembic_config(url), revision)


def schema_revision(url: str) -> tuple[str | None, list[str]]:
    """The database's migration revision (None before the first) and its tables."""
    from alembic.runtime.migration import MigrationContext

    with get_engine(url).connect() as conn:
        return MigrationContext.configure(conn).get_current_revision(), \
            inspect(conn).get_table_names()


class NotMigrated(RuntimeError):
    pass


class NoDatabase(NotMigrated):
    pass


def check_migrated(url: str) -> None:
    """Refuse a database whose schema is not at the latest migration, and a SQLite file
    that does not exist (without creating it: opening it would)."""
    from alembic.script import ScriptDirectory

    path = sqlite_file(url)
    if path is not None and not path.exists():
        raise NoDatabase(f"no database at {path.resolve()}: give its URL (--db or "
                         "LEGIBLE_DATABASE_URL), or create one with `legible db upgrade`")

    head = ScriptDirectory.from_config(alembic_config(url)).get_current_head()
    current, tables = schema_revision(url)
    if current != head:
        state = "is empty" if not tables else f"is at revision {current}"
        raise NotMigrated(f"the database {state}, not at the latest schema ({head}): "
                          f"run `legible db upgrade` (with LEGIBLE_DATABASE_URL={url})")
