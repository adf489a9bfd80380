"""The driver for a design study's document, fresh or rebuilt from its archived trials."""

from __future__ import annotations

from collections.abc import Sequence

from schemas.study import StudyRequest
from services.design.trials import Driver, TrialRecord


def driver_for(request: StudyRequest, records: Sequence[TrialRecord] = ()) -> Driver:
    """OptimizeDriver or CalibrateDriver for `request`, with `records` replayed.

    The drivers (optuna, scipy.optimize and scipy.stats: most of a second to import) are
    imported here, when a design study needs one, not by every coordinator that might.
    """
    if request.optimize is not None:
        from services.design.optimize import OptimizeDriver

        return OptimizeDriver(request.optimize, records)
    if request.calibrate is not None:
        from services.design.calibrate import CalibrateDriver

        return CalibrateDriver(request.calibrate, records)
    raise ValueError("the study is not a design study: it has neither optimize nor calibrate")
