"""The `legible` command line."""

import json
import subprocess
import sys

import pytest
from click.testing import CliRunner

from legible.cli import main

COMMANDS = ["demo", "train", "evaluate", "render", "serve", "admin", "export", "analyze",
            "db", "study"]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_has_help(command):
    result = CliRunner().invoke(main, [command, "--help"])
    assert result.exit_code == 0 and "Usage: main " + command in result.output.replace("legible", "main")


def test_evaluate_runs_scripted_episodes():
    result = CliRunner().invoke(main, ["evaluate", "--controller", "scripted", "--episodes", "1",
                                       "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert len(summary["episodes"]) == 3
    assert {e["category"] for e in summary["episodes"]} == {"same_side", "different_side", "middle"}
    assert summary["success_rate"] == 1.0


def test_unbuilt_commands_say_so_and_fail():
    result = CliRunner().invoke(main, ["train", "--reward", "x"])  # until the learning issue lands
    assert result.exit_code == 2 and "not built yet" in result.output


def test_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "legible.cli", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "train" in out and "demo" in out
