"""The `legible` subcommands, one module per kind of work (legible/cli.py joins them)."""
