"""Shared pieces of the design-study tests: coarse band grids and in-process solves."""

from __future__ import annotations

from typing import Any

import numpy as np

from core.metrics import exact_third_octave, third_octave_centres
from schemas.design_study import trial_variant
from schemas.study import StudyRequest
from services.design.local import solve_variant

SLEEPERS = 60  # explicit, short track: fast solves


def band_frequencies(lowest: float, highest: float, per_band: int = 3) -> list[float]:
    """`per_band` frequencies log-spaced inside each one-third-octave band, Hz."""
    centres = exact_third_octave(third_octave_centres(lowest, highest))
    offsets = (np.arange(per_band) - (per_band - 1) / 2) / (10 * per_band)
    return sorted((centres[:, None] * 10 ** offsets[None, :]).ravel().tolist())


def case(lowest: float, highest: float, absorber: dict[str, Any] | None = None,
         **groups: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {"track": {"sleepers_each_side": SLEEPERS},
                           "frequencies": {"values": band_frequencies(lowest, highest)},
                           **groups}
    if absorber is not None:
        doc["absorber"] = absorber
    return doc


def solve_params(request: StudyRequest, params: dict[str, float]) -> dict[str, np.ndarray]:
    return solve_variant(trial_variant(request, params, 0))
