"""Shared study documents for the schema tests."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

# The Fig. 3 document, verbatim.
FIG3 = {"name": "fig3", "absorber": {"model": "beam", "length": 1.2}, "excitation": {"z": 0.3},
        "frequencies": {"start": 50, "stop": 3000, "count": 300, "spacing": "log"},
        "outputs": {"transfer_z": [0.6, 1.2, 3.0]}, "sweep": {"absorber.length": [0.6, 1.2, 2.4]}}

# A small case: short track, few frequencies (fast to solve in tests).
SMALL = {"name": "small", "track": {"sleepers_each_side": 20}, "absorber": {},
         "excitation": {"position": "midspan"},
         "frequencies": {"start": 100, "stop": 2000, "count": 12, "spacing": "log"},
         "outputs": {"transfer_z": [0.6, 1.8]}}


@pytest.fixture
def fig3() -> dict[str, Any]:
    return copy.deepcopy(FIG3)


@pytest.fixture
def small() -> dict[str, Any]:
    return copy.deepcopy(SMALL)


def load_example(name: str) -> dict[str, Any]:
    return json.loads((EXAMPLES / name).read_text(encoding="utf-8"))


def locs(exc: Any) -> list[tuple[Any, ...]]:
    """The error locations of a ValidationError."""
    return [tuple(e["loc"]) for e in exc.errors()]
