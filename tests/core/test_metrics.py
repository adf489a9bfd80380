"""Decay rates, bands and levels against closed forms."""

import numpy as np
from numpy.testing import assert_allclose

from core import metrics


def test_en15461_weights_run_halfway_between_points():
    x = np.array([0.0, 1.0, 3.0, 7.0])
    assert_allclose(metrics.en15461_weights(x), [0.5, 1.5, 3.0, 4.0])


def test_en15461_decay_rate_of_a_pure_exponential_on_a_fine_grid():
    beta = 0.3  # 1/m amplitude decay: 20 log10(e) beta dB/m
    x = np.linspace(0, 60, 60001)
    u = np.exp(-beta * x)[None, :]
    assert_allclose(metrics.decay_rate_en15461(u, x), 20 * np.log10(np.e) * beta, rtol=2e-3)


def test_5span_decay_rate_of_a_pure_exponential():
    beta, d = 0.5, 0.6
    dr = metrics.decay_rate_5span(np.array([1.0]), np.array([np.exp(-beta * 5 * d)]), d)
    assert_allclose(dr, 20 * np.log10(np.e) * beta, rtol=1e-12)


def test_third_octave_bands_and_average():
    c = metrics.third_octave_centres(250, 1000)
    assert_allclose(c, [250, 315, 400, 500, 630, 800, 1000])
    f = np.array([990.0, 1000.0, 1100.0, 1200.0])
    avg = metrics.band_average(f, np.array([1.0, 3.0, 5.0, 100.0]), np.array([1000.0]))
    assert_allclose(avg, [3.0])  # 1200 Hz lies in the 1250 Hz band (edge 1122 Hz)


def test_levels_and_noise_reduction():
    assert_allclose(metrics.level_db(np.array([1e-18, 1e-16])), [0.0, 20.0])
    assert_allclose(
        metrics.noise_reduction_db(np.array([4.0]), np.array([1.0])), [6.0206], rtol=1e-4
    )
