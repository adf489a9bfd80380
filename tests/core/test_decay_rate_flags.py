"""Each reason `decay_rate_unreliable` gives, alone: a dip, DR5 <= 0, a rate below the limit.

Each row below trips exactly one reason, so dropping any one of them from the flag fails here
(on the paper's track a non-positive DR5 mostly comes with a dip, which hid its own check).
"""

import numpy as np
from numpy.testing import assert_array_equal

from core import metrics

X = np.array([0.0, 0.15, 0.3, 0.6, 1.2, 2.4, 4.8, 9.6])  # m from the load


def test_each_reason_flags_on_its_own():
    quiet = np.exp(-0.2 * X)  # decays 1.7 dB/m: above the limit of points out to 9.6 m
    dip = quiet.copy()
    dip[2] = 2.5  # a measured point moving 2.5x the load point
    u = np.array([quiet, dip, quiet, quiet])
    dr_en = metrics.decay_rate_en15461(u, X)
    limit = metrics.en15461_reliability_limit(X)
    dr_en[3] = 0.5 * limit  # too slow a decay to be resolved by these points
    dr5 = np.array([3.0, 3.0, -0.1, 3.0])  # row 2: only DR5 says so
    assert dr_en[[0, 1, 2]].min() > limit
    flags = metrics.decay_rate_unreliable(u, X, dr_en, dr5)
    assert_array_equal(flags, [False, True, True, True])


def test_zero_dr5_is_unreliable():
    u = np.exp(-0.2 * X)[None, :]
    dr_en = metrics.decay_rate_en15461(u, X)
    assert metrics.decay_rate_unreliable(u, X, dr_en, np.array([0.0]))[0]
