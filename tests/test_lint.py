"""The tree passes the project's linter and type checker (ruff, mypy; configured in pyproject.toml).

Both are in the test extras and are run as modules of this interpreter, so a venv used without
its bin/ on PATH still checks (it used to skip silently there)."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _require(module: str) -> None:
    if importlib.util.find_spec(module) is None:
        pytest.fail(f"{module} is missing: install the test extras (pip install -e '.[test]')")


def test_ruff_finds_nothing():
    _require("ruff")
    done = subprocess.run([sys.executable, "-m", "ruff", "check", str(ROOT)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-3000:]


def test_mypy_finds_nothing_in_schemas_and_services():
    _require("mypy")
    done = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stdout[-3000:]
