"""The findings of Liu, Wu & Li (2009) section 3-4 (physics.md section 5), with stated tolerances.

Computed on the default track (150 sleepers each side, tiled 1.2 m absorbers) from 40 to 3000 Hz.
"""

import dataclasses

import numpy as np
import pytest
from scipy.signal import find_peaks

from core.params import Absorber, Bar, Track
from core.solver import solve

F = np.geomspace(40, 3000, 300)
MIDSPAN, SLEEPER = 0.3, 0.0


@pytest.fixture(scope="module")
def runs():
    cases = {
        "bare": None,
        "beam": Absorber(),
        "rigid": Absorber(model="rigid"),
        "0.6 m": Absorber(length=0.6),
        "2.4 m": Absorber(length=2.4),
    }
    return {
        (name, z): solve(Track(absorber=ab), F, z)
        for name, ab in cases.items()
        for z in (MIDSPAN, SLEEPER)
    }


def band(lo, hi):
    return (F >= lo) & (F <= hi)


def peak_frequency(values, lo, hi):
    s = band(lo, hi)
    return F[s][np.argmax(values[s])]


@pytest.mark.parametrize(
    ("lo", "hi", "expected"),
    [(50, 150, 80), (300, 800, 500), (800, 1300, 1100)],
    ids=["ballast", "pad", "pinned-pinned"],
)
def test_bare_track_resonances_near_80_500_1100_hz(runs, lo, hi, expected):
    f_peak = peak_frequency(np.abs(runs["bare", MIDSPAN].point_receptance), lo, hi)
    assert abs(f_peak / expected - 1) < 0.12


def test_pinned_pinned_is_a_dip_above_a_sleeper(runs):
    s = band(900, 1300)
    f_dip = F[s][np.argmin(np.abs(runs["bare", SLEEPER].point_receptance[s]))]
    assert abs(f_dip / 1100 - 1) < 0.05


def test_absorber_suppresses_the_pinned_pinned_peak(runs):
    s = band(900, 1200)
    bare = np.abs(runs["bare", MIDSPAN].point_receptance[s]).max()
    treated = np.abs(runs["beam", MIDSPAN].point_receptance[s]).max()
    assert 20 * np.log10(bare / treated) > 5.0  # 7.2 dB computed


@pytest.mark.parametrize("case", ["bare", "beam"])
@pytest.mark.parametrize("z", [MIDSPAN, SLEEPER], ids=["midspan", "sleeper"])
def test_decay_rate_peaks_near_20_db_per_m_around_300_hz(runs, case, z):
    """Figs. 3-4 (section 3): "reach a peak about 20 dB/m at 300 Hz", with and without absorber.

    Read as 20 +- 10 % and 300 Hz +- 10 %; computed 21.0-21.3 dB/m at 285-289 Hz. (Measured over
    four spans instead of five, the peak falls to 0.8 of itself, ~17 dB/m: outside.)
    """
    dr = runs[case, z].decay_rate_5span
    s = band(150, 500)
    assert 18 < dr[s].max() < 22
    assert abs(F[s][np.argmax(dr[s])] / 300 - 1) < 0.10


@pytest.mark.parametrize("z", [MIDSPAN, SLEEPER], ids=["midspan", "sleeper"])
def test_absorber_raises_decay_rate_and_cuts_rail_energy_over_600_1100_hz(runs, z):
    s = band(600, 1100)
    for key in ("decay_rate_5span", "decay_rate_en15461"):
        ratio = getattr(runs["beam", z], key)[s].mean() / getattr(runs["bare", z], key)[s].mean()
        assert ratio > 2.5, key  # 3.4-4.7x computed
    drop = 10 * np.log10(
        runs["bare", z].energy_rail[s].sum() / runs["beam", z].energy_rail[s].sum()
    )
    assert drop > 4.0  # 6.4 (sleeper) and 8.0 dB (midspan) computed


def test_upper_bar_energy_exceeds_rail_up_to_about_300_hz_then_falls_below(runs):
    r = runs["beam", MIDSPAN]
    ratio = r.energy_upper / r.energy_rail
    assert np.all(ratio[F < 250] > 1)
    assert np.all(ratio[F > 450] < 1)
    crossing = F[np.argmax(ratio < 1)]
    assert 250 < crossing < 450  # 380 Hz computed (the paper reads "about 300 Hz")


def test_bottom_bar_energy_far_above_rail_near_second_rigid_resonance(runs):
    r = runs["beam", MIDSPAN]
    s = band(650, 750)
    assert (r.energy_bottom / r.energy_rail)[s].max() > 5  # 14.6x computed


@pytest.mark.parametrize("z", [MIDSPAN, SLEEPER], ids=["midspan", "sleeper"])
def test_rigid_body_motion_dominates_the_absorber_response_at_697_hz(runs, z):
    r = runs["beam", z]
    i = np.argmin(np.abs(F - 697))
    for bar in ("bottom", "upper"):
        assert getattr(r, f"energy_{bar}_rigid")[i] > 1.5 * getattr(r, f"energy_{bar}_bending")[i]


def test_bending_modes_add_peaks_to_bar_energy_near_1580_and_1859_hz():
    f = np.linspace(1400, 2000, 601)
    r = solve(Track(absorber=Absorber()), f, MIDSPAN)
    bottom_peaks = f[find_peaks(r.energy_bottom)[0]]
    upper_peaks = f[find_peaks(r.energy_upper)[0]]
    assert np.min(np.abs(bottom_peaks / 1580 - 1)) < 0.03
    assert np.min(np.abs(upper_peaks / 1859 - 1)) < 0.01


@pytest.mark.parametrize("case", ["0.6 m", "2.4 m", "rigid"])
@pytest.mark.parametrize("z", [MIDSPAN, SLEEPER], ids=["midspan", "sleeper"])
def test_length_and_bar_model_barely_change_decay_and_rail_energy(runs, case, z):
    ref, other = runs["beam", z], runs[case, z]
    energy_db = np.abs(10 * np.log10(other.energy_rail / ref.energy_rail))
    assert energy_db.max() < 2.0  # <= 1.5 dB computed
    assert np.abs(other.decay_rate_5span - ref.decay_rate_5span).max() < 3.0  # <= 2.4 dB/m


TABLE2 = {  # width x height (m) per side of the web: bottom, upper
    1: ((0.033, 0.027), (0.03, 0.0127)),
    2: ((0.03, 0.03), (0.03, 0.0127)),
    3: ((0.0225, 0.04), (0.03, 0.0127)),
    4: ((0.03, 0.03), (0.033, 0.012)),
    5: ((0.03, 0.03), (0.03, 0.0127)),
    6: ((0.03, 0.03), (0.017, 0.023)),
}


def test_cross_section_barely_changes_decay_and_rail_energy():
    f = F[::3]
    base = Absorber()
    results = []
    for bottom, upper in TABLE2.values():
        ab = dataclasses.replace(
            base, bottom=Bar.from_section(*bottom), upper=Bar.from_section(*upper)
        )
        results.append(solve(Track(absorber=ab), f, MIDSPAN))
    energy = np.array([10 * np.log10(r.energy_rail) for r in results])
    dr = np.array([r.decay_rate_5span for r in results])
    assert np.ptp(energy, axis=0).max() < 1.5
    assert np.ptp(dr, axis=0).max() < 2.5
    # ... while the bars' own energy does change with the second moment of area
    bars = np.array([10 * np.log10(r.energy_bottom) for r in results])
    assert np.ptp(bars, axis=0).max() > 1.0
