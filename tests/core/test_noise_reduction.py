"""The overall rail-noise reduction of band energies: the one implementation results and design
studies share (core.metrics.overall_noise_reduction_db)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.metrics import a_weighting_db, overall_noise_reduction_db


def test_equal_weights_is_the_ratio_of_the_band_energy_sums_in_db() -> None:
    without, with_ = np.array([4.0, 1.0, 5.0]), np.array([1.0, 1.0, 3.0])
    assert overall_noise_reduction_db(without, with_) == pytest.approx(10 * math.log10(10 / 5))


def test_a_uniform_drop_is_that_drop_whatever_the_weights() -> None:
    without = np.array([3.0, 7.0, 2.0, 9.0])
    weights = a_weighting_db(np.array([125.0, 250.0, 500.0, 1000.0]))
    got = overall_noise_reduction_db(without, without / 10 ** 0.6, weights)
    assert got == pytest.approx(6.0, rel=1e-12)


def test_weights_in_db_scale_each_band_s_energy() -> None:
    # band 2 weighted +10 dB (x10): (1 + 10*2) / (1 + 10*1)
    got = overall_noise_reduction_db(np.array([1.0, 2.0]), np.array([1.0, 1.0]),
                                     np.array([0.0, 10.0]))
    assert got == pytest.approx(10 * math.log10(21 / 11))


def test_bands_not_finite_in_both_or_zero_with_are_left_out() -> None:
    without = np.array([2.0, np.nan, 5.0, 1.0])
    with_ = np.array([1.0, 1.0, np.inf, 0.0])
    assert overall_noise_reduction_db(without, with_) == pytest.approx(10 * math.log10(2.0))
    assert math.isnan(overall_noise_reduction_db(np.array([np.nan]), np.array([1.0])))
