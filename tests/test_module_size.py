"""Production modules stay small: over 400 lines, a module's docstring must say why."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LIMIT = 400


def test_modules_over_the_limit_say_why_in_their_docstring() -> None:
    unexplained = []
    for path in sorted([*ROOT.glob("core/**/*.py"), *ROOT.glob("schemas/**/*.py"),
                        *ROOT.glob("services/**/*.py")]):
        text = path.read_text(encoding="utf-8")
        lines = text.count("\n")
        if lines > LIMIT and f"{LIMIT} lines" not in (ast.get_docstring(ast.parse(text)) or ""):
            unexplained.append(f"{path.relative_to(ROOT)} ({lines} lines)")
    assert not unexplained, f"over {LIMIT} lines without a reason in the docstring: {unexplained}"
