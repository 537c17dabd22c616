"""One command-line tool, `legible`, with a subcommand per job (legible/commands/).

Subcommands import their modules lazily, so `legible --help` stays instant and a missing
optional part only affects its own command.
"""

from __future__ import annotations

from legible.commands import (  # noqa: F401 (they register)
    analysis,
    experiments,
    languages,
    planners,
    server,
)
from legible.commands.common import main

__all__ = ["main"]

if __name__ == "__main__":
    main()
