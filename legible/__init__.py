"""The `legible` command-line tool (see `legible --help`)."""
