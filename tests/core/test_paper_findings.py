"""The findings of Liu, Wu & Li (2009) section 3-4 (physics.md section 5), held to the tolerances
of services.paper.findings.CRITERIA, the one source report.md reads too (the only services import
core tests make). Frequencies located on the grid get its resolution_allowance.

Computed on the default track (150 sleepers each side, tiled 1.2 m absorbers) from 40 to 3000 Hz.
"""

import dataclasses

import numpy as np
import pytest
from scipy.signal import find_peaks

from core.params import Absorber, Bar, Track
from core.solver import solve
from services.paper.findings import (
    BOTTOM_ABOVE_BAND_HZ,
    CRITERIA,
    DR_PEAK_SEARCH_HZ,
    RESONANCE_SEARCH_HZ,
    resolution_allowance,
)

F = np.geomspace(40, 3000, 300)
C = CRITERIA
RES = resolution_allowance(F)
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
    ("expected", "search"),
    list(zip(C.resonances_hz, RESONANCE_SEARCH_HZ, strict=True)),
    ids=["ballast", "pad", "pinned-pinned"],
)
def test_bare_track_resonances_near_80_500_1100_hz(runs, expected, search):
    f_peak = peak_frequency(np.abs(runs["bare", MIDSPAN].point_receptance), *search)
    assert C.within_about(f_peak, expected, RES)  # 74, 523, 1061 Hz computed


def test_pinned_pinned_is_a_dip_above_a_sleeper(runs):
    s = band(*RESONANCE_SEARCH_HZ[2])
    f_dip = F[s][np.argmin(np.abs(runs["bare", SLEEPER].point_receptance[s]))]
    assert C.within_about(f_dip, C.resonances_hz[2], RES)  # 1092 Hz computed


def test_absorber_suppresses_the_pinned_pinned_peak(runs):
    s = band(900, 1200)
    bare = np.abs(runs["bare", MIDSPAN].point_receptance[s]).max()
    treated = np.abs(runs["beam", MIDSPAN].point_receptance[s]).max()
    assert 20 * np.log10(bare / treated) >= C.pinned_pinned_drop_db  # 7.2 dB computed


@pytest.mark.parametrize("case", ["bare", "beam"])
@pytest.mark.parametrize("z", [MIDSPAN, SLEEPER], ids=["midspan", "sleeper"])
def test_decay_rate_peaks_near_20_db_per_m_around_300_hz(runs, case, z):
    """Figs. 3-4 (section 3): "reach a peak about 20 dB/m at 300 Hz", with and without absorber.

    Read as 20 +- 10 % and 300 Hz +- 10 %; computed 21.0-21.3 dB/m at 285-289 Hz. (Measured over
    four spans instead of five, the peak falls to 0.8 of itself, ~17 dB/m: outside.)
    """
    dr = runs[case, z].decay_rate_5span
    s = band(*DR_PEAK_SEARCH_HZ)
    assert C.within_about(dr[s].max(), C.dr_peak_db_per_m)
    assert C.within_about(F[s][np.argmax(dr[s])], C.dr_peak_hz, RES)


@pytest.mark.parametrize("z", [MIDSPAN, SLEEPER], ids=["midspan", "sleeper"])
def test_absorber_raises_decay_rate_and_cuts_rail_energy_over_600_1100_hz(runs, z):
    s = band(600, 1100)
    for key in ("decay_rate_5span", "decay_rate_en15461"):
        ratio = getattr(runs["beam", z], key)[s].mean() / getattr(runs["bare", z], key)[s].mean()
        assert ratio >= C.dr_rise_factor, key  # 3.4-4.7x computed
    drop = 10 * np.log10(
        runs["bare", z].energy_rail[s].sum() / runs["beam", z].energy_rail[s].sum()
    )
    assert drop >= C.rail_energy_drop_db  # 6.4 (sleeper) and 8.0 dB (midspan) computed


def test_upper_bar_energy_exceeds_rail_up_to_about_300_hz_then_falls_below(runs):
    r = runs["beam", MIDSPAN]
    ratio = r.energy_upper / r.energy_rail
    lo, hi = C.upper_crossing_hz
    assert np.all(ratio[F < lo] > 1)
    assert np.all(ratio[F > hi] < 1)  # crossing at 380 Hz computed (the paper: "about 300 Hz")


def test_bottom_bar_energy_far_above_rail_near_second_rigid_resonance(runs):
    r = runs["beam", MIDSPAN]
    s = band(*BOTTOM_ABOVE_BAND_HZ)
    over_db = 10 * np.log10((r.energy_bottom / r.energy_rail)[s].max())
    assert over_db >= C.bottom_above_db  # 11.6 dB computed


@pytest.mark.parametrize("z", [MIDSPAN, SLEEPER], ids=["midspan", "sleeper"])
def test_rigid_body_motion_dominates_the_absorber_response_at_697_hz(runs, z):
    r = runs["beam", z]
    i = np.argmin(np.abs(F - 697))
    for bar in ("bottom", "upper"):
        rigid = getattr(r, f"energy_{bar}_rigid")[i]
        bending = getattr(r, f"energy_{bar}_bending")[i]
        assert rigid >= C.rigid_over_bending * bending  # 2.1x (upper, sleeper) and more computed


def test_bending_modes_add_peaks_to_bar_energy_near_1580_and_1859_hz():
    f = np.linspace(1400, 2000, 601)
    r = solve(Track(absorber=Absorber()), f, MIDSPAN)
    bottom_peaks = f[find_peaks(r.energy_bottom)[0]]
    upper_peaks = f[find_peaks(r.energy_upper)[0]]
    tol = C.bending_peak_tolerance + resolution_allowance(f)
    assert np.min(np.abs(bottom_peaks / 1580 - 1)) <= tol  # 1598 Hz computed
    assert np.min(np.abs(upper_peaks / 1859 - 1)) <= tol  # 1861 Hz computed


@pytest.mark.parametrize("case", ["0.6 m", "2.4 m", "rigid"])
@pytest.mark.parametrize("z", [MIDSPAN, SLEEPER], ids=["midspan", "sleeper"])
def test_length_and_bar_model_barely_change_decay_and_rail_energy(runs, case, z):
    ref, other = runs["beam", z], runs[case, z]
    energy_db = np.abs(10 * np.log10(other.energy_rail / ref.energy_rail))
    assert energy_db.max() <= C.length_spread_rail_db  # <= 1.5 dB computed
    dr_diff = np.abs(other.decay_rate_5span - ref.decay_rate_5span).max()
    assert dr_diff <= C.length_spread_dr_db_per_m  # <= 2.4 dB/m computed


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
    assert np.ptp(energy, axis=0).max() <= C.section_spread_rail_db
    assert np.ptp(dr, axis=0).max() <= C.section_spread_dr_db_per_m
    # ... while the bars' own energy does change with the second moment of area
    bars = np.array([10 * np.log10(r.energy_bottom) for r in results])
    assert np.ptp(bars, axis=0).max() > 1.0
