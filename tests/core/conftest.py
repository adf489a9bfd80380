"""Shared small tracks for the core tests."""

import numpy as np

from core.params import Absorber, Track

SMALL = 10  # sleepers each side: small enough for the dense oracle, big enough for the physics
ORACLE_HZ = np.array([45.0, 250.0, 697.0, 1100.0, 1580.0, 2800.0])


def small_track(absorber: Absorber | None = None, **kw) -> Track:
    return Track(sleepers_each_side=kw.pop("sleepers_each_side", SMALL), absorber=absorber, **kw)
