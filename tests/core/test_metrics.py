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


def test_a_weighting_matches_the_iec_61672_table_at_the_third_octave_centres():
    # IEC 61672-1 Table 3 (A-weighting, dB, rounded to 0.1 dB), nominal band centres
    table = {50: -30.2, 63: -26.2, 80: -22.5, 100: -19.1, 125: -16.1, 160: -13.4, 200: -10.9,
             250: -8.6, 315: -6.6, 400: -4.8, 500: -3.2, 630: -1.9, 800: -0.8, 1000: 0.0,
             1250: 0.6, 1600: 1.0, 2000: 1.2, 2500: 1.3, 3150: 1.2, 4000: 1.0, 5000: 0.5}
    nominal = np.array(list(table), dtype=float)
    got = metrics.a_weighting_db(metrics.exact_third_octave(nominal))
    assert_allclose(got, list(table.values()), atol=0.05 + 1e-9)
    assert abs(float(metrics.a_weighting_db(np.array(1000.0)))) < 1e-3
