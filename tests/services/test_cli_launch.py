"""The console script's launcher pauses garbage collection only while the CLI is imported."""

import gc
import tomllib
from pathlib import Path

import pytest

from services.cli import launch
from services.cli import main as cli

ROOT = Path(__file__).resolve().parents[2]


def test_the_console_script_and_python_m_go_through_the_launcher() -> None:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["railsweep"] == "services.cli.launch:main"
    assert "from services.cli.launch import main" in (ROOT / "services/cli/__main__.py").read_text()


def test_a_command_runs_with_the_collector_on(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[bool, bool]] = []

    def command(*, fresh_process: bool) -> int:
        seen.append((gc.isenabled(), fresh_process))
        return 7

    monkeypatch.setattr(cli, "main", command)
    try:
        assert launch.main() == 7
    finally:
        gc.unfreeze()
    assert seen == [(True, True)]  # and told it runs in a process of its own
    assert gc.isenabled()
