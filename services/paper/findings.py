"""The paper's findings (its figures' discussion and conclusions) checked against the numbers
`railsweep paper` computed, each a Finding with the criterion it was held to.

CRITERIA is the one source of those criteria's values: the checks and the criterion texts in
report.md both read it (changing a value is a physics decision; it shows in the report digest).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import find_peaks

from services.paper.studies import PaperStudy
from services.results.analysis import energy_level_db, noise_reductions
from services.results.series import VariantSeries

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Criteria:
    """One tolerance per finding (Hz, dB, dB/m, fractions), held by report.md and by
    tests/core/test_paper_findings.py alike.

    Where the paper states a number ("about 80, 500 and 1100 Hz", "a peak about 20 dB/m at
    300 Hz", section 3 on Figs. 3-4) it is read as that number +- `about`. Where it states only a
    direction ("suppressed", "significantly increased", "much higher", "dominant", "almost the
    same") the value is the strictest one either check held before this table was shared: the
    paper's text gives no number to narrow it to. Frequencies located on a sampled grid get
    `resolution_allowance(f)` on top (half the grid's largest relative step), not a second value.
    """

    about: float = 0.10  # "about X" / "at X" read as X +- 10 %
    resonances_hz: tuple[float, float, float] = (80, 500, 1100)  # ballast, pad, pinned-pinned
    pinned_pinned_drop_db: float = 5.0  # bare pinned-pinned peak over the absorber's, same band
    dr_peak_db_per_m: float = 20.0  # DR5 maximum over 150-500 Hz: 20 +- `about` ...
    dr_peak_hz: float = 300.0  # ... at 300 Hz +- `about`
    dr_rise_factor: float = 2.5  # mean decay rate over 600-1100 Hz, with / without absorber
    rail_energy_drop_db: float = 4.0  # rail energy over 600-1100 Hz, without / with
    upper_crossing_hz: tuple[float, float] = (250, 450)  # upper bar above the rail at every f
    # below, below it at every f above (the paper's "about 300 Hz": we compute 380 Hz, see below)
    bottom_above_db: float = 7.0  # bottom bar over the rail, maximum over 650-750 Hz
    rigid_over_bending: float = 1.5  # rigid-body / bending energy of each bar at 697 Hz
    bending_peak_tolerance: float = 0.03  # bar-energy peaks near 1580 and 1859 Hz
    length_spread_rail_db: float = 2.0  # Figs. 7-8: rail energy, any variant to any other
    length_spread_dr_db_per_m: float = 3.0  # ... and DR5
    section_spread_rail_db: float = 1.5  # Figs. 9-10, the same for the cross-sections
    section_spread_dr_db_per_m: float = 2.5
    table1_tolerance_percent: float = 5.0  # each Table 1 value to its nearest computed mode

    def within_about(self, value: float, paper: float, allowance: float = 0.0) -> bool:
        """Whether `value` is within `about` (+ `allowance`, a fraction) of the paper's number."""
        return abs(value / paper - 1) <= self.about + allowance


CRITERIA = Criteria()


# --------------------------------------------------------------------------- findings


@dataclass(frozen=True)
class Finding:
    """One finding of the paper, the number we computed for it and whether it holds."""

    claim: str
    computed: str
    holds: bool
    criterion: str = ""


def resolution_allowance(f: np.ndarray) -> float:
    """Half the largest relative step of the frequency grid `f` (a fraction).

    A maximum or a crossing located on the grid lies within half a step of the sampled one, so a
    tolerance on where it lies widens by this much: 0.7 % on the 300-point test grid (40-3000 Hz),
    2.1 % for `railsweep paper --count 100` (50-3000 Hz). Values (dB, dB/m) get no allowance.
    """
    f = np.asarray(f, dtype=float)
    return float(np.max(f[1:] / f[:-1]) - 1) / 2


RESONANCE_SEARCH_HZ = ((50, 150), (300, 800), (800, 1300))  # where each resonance is looked for
DR_PEAK_SEARCH_HZ = (150, 500)
BOTTOM_ABOVE_BAND_HZ = (650, 750)  # around the second rigid-body resonance (697 Hz)


def _dr5(v: VariantSeries) -> np.ndarray:
    if v.decay_rate_5span is None:
        raise ValueError(f"variant {v.label!r} has no DR5 decay rate in its results")
    return v.decay_rate_5span


def nearest_index(f: np.ndarray, hz: float) -> int:
    return int(np.argmin(np.abs(f - hz)))


def _band(f: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (f >= lo) & (f <= hi)


def _peak_in(f: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float | None:
    """Frequency (Hz) of the largest local maximum of y within [lo, hi], or None."""
    peaks, _ = find_peaks(np.asarray(y, dtype=float))
    peaks = [p for p in peaks if lo <= f[p] <= hi]
    if not peaks:
        return None
    return float(f[max(peaks, key=lambda p: y[p])])


def _dip_in(f: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float | None:
    return _peak_in(f, -np.asarray(y, dtype=float), lo, hi)


def _fmt_hz(x: float | None) -> str:
    return "none" if x is None else f"{x:.0f} Hz"


def receptance_findings(fig3: Sequence[VariantSeries], fig4: Sequence[VariantSeries]
                        ) -> list[Finding]:
    """Resonances near 80, 500 and 1100 Hz; the pinned-pinned peak/dip; its suppression."""
    bare_mid, abs_mid = fig3
    bare_sl, _ = fig4
    f = bare_mid.frequency_hz
    mag = np.abs(bare_mid.point_receptance)
    c = CRITERIA
    res = resolution_allowance(f)
    found = {hz: _peak_in(f, mag, lo, hi)
             for hz, (lo, hi) in zip(c.resonances_hz, RESONANCE_SEARCH_HZ, strict=True)}
    ok = all(v is not None and c.within_about(v, hz, res) for hz, v in found.items())
    out = [Finding("Receptance resonances near 80 Hz (track on ballast), 500 Hz (rail on pads), "
                   "1100 Hz (pinned-pinned) [bare track, mid-span force]",
                   ", ".join(f"{_fmt_hz(v)} (paper {hz} Hz)" for hz, v in found.items()), ok,
                   f"a local maximum of |receptance| within {100 * c.about:g} % of each "
                   f"(+ {100 * res:.1f} % grid resolution)")]
    pp_hz = c.resonances_hz[2]
    pp_peak = found[pp_hz]
    sl_mag = np.abs(bare_sl.point_receptance)
    pp_dip = _dip_in(bare_sl.frequency_hz, sl_mag, *RESONANCE_SEARCH_HZ[2])
    out.append(Finding(
        "Pinned-pinned: a peak for mid-span forcing, a dip above a sleeper [bare track]",
        f"mid-span peak at {_fmt_hz(pp_peak)}; above-sleeper dip at {_fmt_hz(pp_dip)}",
        pp_peak is not None and pp_dip is not None and c.within_about(pp_dip, pp_hz, res),
        "a local maximum (mid-span) and a local minimum (sleeper) of |receptance|, the minimum "
        f"within {100 * c.about:g} % of {pp_hz:g} Hz (+ {100 * res:.1f} % grid resolution)"))
    if pp_peak is not None:
        i = nearest_index(f, pp_peak)
        drop = 20 * math.log10(mag[i] / abs(abs_mid.point_receptance[i]))
        abs_peak = _peak_in(f, np.abs(abs_mid.point_receptance), pp_peak * 0.9, pp_peak * 1.1)
        height = (20 * math.log10(mag[i] / np.median(mag[_band(f, 800, 1300)])))
        out.append(Finding(
            "The absorber suppresses the pinned-pinned peak [mid-span force]",
            f"at {pp_peak:.0f} Hz the receptance with absorber is {drop:.1f} dB below the bare "
            f"track's (bare peak {height:.1f} dB above its 800-1300 Hz median); with absorber "
            f"{'a local peak remains at ' + _fmt_hz(abs_peak) if abs_peak else 'no local peak'}"
            " within +-10 %", drop >= c.pinned_pinned_drop_db,
            f"at least {c.pinned_pinned_drop_db:g} dB lower"))
    return out


def decay_findings(fig3: Sequence[VariantSeries], fig4: Sequence[VariantSeries]
                   ) -> list[Finding]:
    """DR peak near 20 dB/m around 300 Hz; DR rises and rail energy falls over 600-1100 Hz."""
    c = CRITERIA
    out = []
    for name, (bare, treated) in (("mid-span", fig3), ("above a sleeper", fig4)):
        f = bare.frequency_hz
        res = resolution_allowance(f)
        sel = _band(f, *DR_PEAK_SEARCH_HZ)
        peaks = []
        for v in (bare, treated):
            dr = _dr5(v)
            i = int(np.argmax(np.where(sel, dr, -np.inf)))
            peaks.append((float(dr[i]), float(f[i])))
        ok = all(c.within_about(p, c.dr_peak_db_per_m)
                 and c.within_about(hz, c.dr_peak_hz, res) for p, hz in peaks)
        out.append(Finding(
            f"Decay rate peaks near 20 dB/m around 300 Hz, with and without absorber "
            f"[{name}, DR\u2085]",
            f"without: {peaks[0][0]:.1f} dB/m at {peaks[0][1]:.0f} Hz; with: {peaks[1][0]:.1f} "
            f"dB/m at {peaks[1][1]:.0f} Hz", ok,
            f"both maxima over {DR_PEAK_SEARCH_HZ[0]:g}-{DR_PEAK_SEARCH_HZ[1]:g} Hz within "
            f"{100 * c.about:g} % of {c.dr_peak_db_per_m:g} dB/m and of {c.dr_peak_hz:g} Hz "
            f"(+ {100 * res:.1f} % grid resolution)"))
        sel = _band(f, 600, 1100)
        dr_bare = float(np.mean(_dr5(bare)[sel]))
        dr_abs = float(np.mean(_dr5(treated)[sel]))
        out.append(Finding(
            f"With the absorber the decay rate rises markedly over 600-1100 Hz [{name}]",
            f"mean DR\u2085 over 600-1100 Hz: {dr_bare:.2f} dB/m without, {dr_abs:.2f} dB/m "
            f"with ({dr_abs / dr_bare:.1f}x)", dr_abs >= c.dr_rise_factor * dr_bare,
            f"mean DR\u2085 at least {c.dr_rise_factor:g} times as high"))
        e_bare = float(np.mean(bare.energy["rail"][sel]))
        e_abs = float(np.mean(treated.energy["rail"][sel]))
        drop = 10 * math.log10(e_bare / e_abs)
        out.append(Finding(
            f"... and the rail energy falls there [{name}]",
            f"mean rail energy over 600-1100 Hz {drop:.1f} dB lower with the absorber",
            drop >= c.rail_energy_drop_db, f"at least {c.rail_energy_drop_db:g} dB lower"))
    return out


def bar_energy_findings(fig3: Sequence[VariantSeries], fig4: Sequence[VariantSeries]
                        ) -> list[Finding]:
    """Upper bar above the rail up to ~300 Hz and below it above; bottom bar far above ~700 Hz."""
    c = CRITERIA
    x_lo, x_hi = c.upper_crossing_hz
    out = []
    for name, (_, v) in (("mid-span", fig3), ("above a sleeper", fig4)):
        f = v.frequency_hz
        diff = energy_level_db(v.energy["upper_bar"]) - energy_level_db(v.energy["rail"])
        above = diff > 0
        # last frequency from which the upper bar stays below the rail up to 3 kHz
        below_from = None
        for i in range(f.size - 1, -1, -1):
            if above[i]:
                below_from = float(f[i + 1]) if i + 1 < f.size else None
                break
        frac_above_low = float(np.mean(above[f < x_lo]))
        frac_below_high = float(np.mean(~above[f > x_hi]))
        ok = frac_above_low == 1 and frac_below_high == 1
        out.append(Finding(
            f"Upper-bar energy above the rail's up to about 300 Hz, below it at higher "
            f"frequencies [{name}]",
            f"upper bar above the rail at {100 * frac_above_low:.0f} % of frequencies < "
            f"{x_lo:g} Hz; below it from {_fmt_hz(below_from)} on ({100 * frac_below_high:.0f} % "
            f"of frequencies > {x_hi:g} Hz)", ok,
            f"upper above rail at every f < {x_lo:g} Hz, below it at every f > {x_hi:g} Hz (the "
            "paper's 'about 300 Hz'; we compute the crossing near 380 Hz)"))
        sel = _band(f, *BOTTOM_ABOVE_BAND_HZ)
        over = (energy_level_db(v.energy["bottom_bar"][sel])
                - energy_level_db(v.energy["rail"][sel]))
        i = int(np.argmax(over))
        dmax = float(over[i])
        out.append(Finding(
            f"Bottom-bar energy far above the rail's near the second rigid-body resonance "
            f"(~700 Hz) [{name}]",
            f"bottom bar at most {dmax:.1f} dB above the rail over {BOTTOM_ABOVE_BAND_HZ[0]:g}-"
            f"{BOTTOM_ABOVE_BAND_HZ[1]:g} Hz (at {f[sel][i]:.0f} Hz)", dmax >= c.bottom_above_db,
            f"at least {c.bottom_above_db:g} dB above the rail somewhere in "
            f"{BOTTOM_ABOVE_BAND_HZ[0]:g}-{BOTTOM_ABOVE_BAND_HZ[1]:g} Hz"))
    return out


def rigid_findings(fig3: Sequence[VariantSeries], fig4: Sequence[VariantSeries]
                   ) -> list[Finding]:
    """Rigid-body motion dominates the absorber's response (Fig. 6, at 697 Hz and overall)."""
    parts = []
    worst = math.inf
    for name, (_, v) in (("sleeper", fig4), ("mid-span", fig3)):
        i = nearest_index(v.frequency_hz, 697.0)
        for bar in ("upper", "bottom"):
            r = float(v.split[f"{bar}_rigid"][i])
            b = float(v.split[f"{bar}_bending"][i])
            db = 10 * math.log10(r / b)
            worst = min(worst, db)
            parts.append(f"{bar}/{name} {db:.1f} dB")
    sel = v.frequency_hz <= 1500
    crossings = []
    for bar in ("upper", "bottom"):
        f = v.frequency_hz
        bending_wins = (v.split[f"{bar}_bending"] > v.split[f"{bar}_rigid"]) & (f > 697.0)
        first = f[bending_wins][0] if bending_wins.any() else None
        crossings.append(f"{bar} from {_fmt_hz(first)}")
    crossover = ("; bending energy first exceeds rigid-body energy (mid-span, above 697 Hz) at: "
                 + ", ".join(crossings))
    total = {bar: 10 * math.log10(float(np.sum(v.split[f'{bar}_rigid'][sel]))
                                  / float(np.sum(v.split[f'{bar}_bending'][sel])))
             for bar in ("upper", "bottom")}
    return [Finding(
        "Rigid-body motion dominates the absorber's response (Fig. 6, 697 Hz)",
        "rigid-body over bending energy at 697 Hz: " + ", ".join(parts)
        + f"; summed over 50-1500 Hz (mid-span): upper {total['upper']:.1f} dB, bottom "
        f"{total['bottom']:.1f} dB" + crossover,
        worst >= 10 * math.log10(CRITERIA.rigid_over_bending),
        f"rigid-body energy at least {CRITERIA.rigid_over_bending:g} times the bending energy "
        "for both bars and forcings at 697 Hz")]


def spread_findings(study: PaperStudy, variants: Sequence[VariantSeries],
                    what: str, *, rail_db: float, dr_db_per_m: float,
                    reference: int | None = None) -> list[Finding]:
    """Decay rate and rail energy barely change between the variants of a parametric study.

    The spread is the largest difference between any two variants at any computed frequency
    (rail energy in dB, DR5 in dB/m), or, given `reference`, between each variant and that one;
    held to `rail_db` and `dr_db_per_m` (from CRITERIA).
    """
    f = variants[0].frequency_hz
    rail = np.array([energy_level_db(v.energy["rail"]) for v in variants])
    dr = np.array([_dr5(v) for v in variants])
    if reference is None:
        rail_ptp, dr_ptp = np.ptp(rail, axis=0), np.ptp(dr, axis=0)
    else:
        rail_ptp = np.max(np.abs(rail - rail[reference]), axis=0)
        dr_ptp = np.max(np.abs(dr - dr[reference]), axis=0)
    rail_spread, dr_spread = float(rail_ptp.max()), float(dr_ptp.max())
    return [Finding(
        f"{what} barely changes decay rate and rail energy "
        f"[{study.key}: {', '.join(study.labels)}]",
        "largest spread between variants" + ("" if reference is None else
                                             f" and {study.labels[reference]}")
        + f" at any frequency: rail energy {rail_spread:.1f} dB "
        f"(at {f[int(np.argmax(rail_ptp))]:.0f} Hz), DR\u2085 {dr_spread:.1f} dB/m (at "
        f"{f[int(np.argmax(dr_ptp))]:.0f} Hz)",
        rail_spread <= rail_db and dr_spread <= dr_db_per_m,
        f"rail-energy spread <= {rail_db:g} dB and DR\u2085 spread <= {dr_db_per_m:g} dB/m at "
        "every frequency")]


def bending_peak_findings(fig7: Sequence[VariantSeries], fig8: Sequence[VariantSeries]
                          ) -> list[Finding]:
    """Bending modes add peaks to the bars' energy, e.g. at 1580 and 1859 Hz for 1.2 m."""
    out = []
    for name, variants in (("mid-span", fig7), ("above a sleeper", fig8)):
        rigid, _, beam12, _ = variants
        tol = CRITERIA.bending_peak_tolerance + resolution_allowance(beam12.frequency_hz)
        found = []
        for hz in (1580.0, 1859.0):
            best = None
            for key in ("bottom_bar", "upper_bar"):
                p = _peak_in(beam12.frequency_hz, beam12.energy[key], (1 - tol) * hz,
                             (1 + tol) * hz)
                if p is not None and (best is None or abs(p - hz) < abs(best[0] - hz)):
                    best = (p, key)
            found.append((hz, best))
        rigid_peaks = sum(
            _peak_in(rigid.frequency_hz, rigid.energy[k], 1400, 2100) is not None
            for k in ("bottom_bar", "upper_bar"))
        text = "; ".join(
            f"{hz:.0f} Hz: " + (f"peak at {b[0]:.0f} Hz ({b[1].replace('_', ' ')})" if b else
                                f"no peak within {100 * tol:.1f} %") for hz, b in found)
        text += (f"; mass-spring model: {'no' if rigid_peaks == 0 else rigid_peaks} bar-energy "
                 "peak(s) over 1400-2100 Hz")
        out.append(Finding(
            f"Bending modes add peaks to the bars' energy, e.g. 1580 and 1859 Hz for 1.2 m "
            f"[{name}]", text, all(b is not None for _, b in found),
            f"a local maximum of a bar's energy within {100 * CRITERIA.bending_peak_tolerance:g}"
            f" % of both (+ {100 * (tol - CRITERIA.bending_peak_tolerance):.1f} % grid "
            "resolution), 1.2 m beam model"))
    return out


def noise_findings(fig3: Sequence[VariantSeries], fig4: Sequence[VariantSeries]
                   ) -> tuple[list[Finding], list[list[Any]]]:
    """Estimated rail-noise reduction per one-third-octave band and overall."""
    out, rows = [], []
    per: dict[str, Any] = {}
    for name, variants in (("mid-span", fig3), ("above a sleeper", fig4)):
        (r,) = noise_reductions(variants)
        per[name] = r
        sel = np.isin(r.band_centres_hz, (630, 800, 1000))
        out.append(Finding(
            f"The drop in rail energy estimates the drop in rail-radiated noise [{name}]",
            f"overall (bands weighted equally, {r.band_centres_hz[0]:g}-"
            f"{r.band_centres_hz[-1]:g} Hz bands) {r.overall_db:.1f} dB; 630/800/1000 Hz bands "
            + "/".join(f"{x:.1f}" for x in r.per_band_db[sel]) + " dB",
            bool(np.all(r.per_band_db[sel] > 0)) and r.overall_db > 0,
            "positive reduction overall and in the 630, 800 and 1000 Hz bands"))
    mid, sl = per["mid-span"], per["above a sleeper"]
    for i, c in enumerate(mid.band_centres_hz):
        rows.append([f"{c:g}", round(float(mid.per_band_db[i]), 1),
                     round(float(sl.per_band_db[i]), 1)])
    rows.append(["overall", round(mid.overall_db, 1), round(sl.overall_db, 1)])
    return out, rows


# --------------------------------------------------------------------------- tables


def table1_findings(matched: Sequence[Sequence[Any]],
                    computed: Sequence[Sequence[Any]]) -> list[Finding]:
    """How close the computed rail-fixed modes come to Table 1."""
    near = np.array([abs(row[3]) for row in matched])
    one = np.array([abs(row[5]) for row in matched])
    rigid = [row for row in matched if row[0] in (1, 5)]
    rigid_ok = all(row[7] in ("translation", "rotation") for row in rigid)
    n_below = len(computed)
    return [Finding(
        "Table 1: 14 natural frequencies 247-2106 Hz of the 1.2 m absorber (rail fixed); modes 1 "
        "and 5 (247, 697 Hz) rigid-body",
        f"nearest computed mode within {np.median(near):.1f} % (median), {near.max():.1f} % "
        f"(worst); one-to-one match within {np.median(one):.1f} % (median), {one.max():.1f} % "
        f"(worst); mode 1 -> {rigid[0][4]:.0f} Hz {rigid[0][6]} {rigid[0][7]}, mode 5 -> "
        f"{rigid[1][4]:.0f} Hz {rigid[1][6]} {rigid[1][7]}; we find {n_below} modes below "
        "2200 Hz", bool(near.max() <= CRITERIA.table1_tolerance_percent and rigid_ok),
        f"every listed value within {CRITERIA.table1_tolerance_percent:g} % of a computed mode; "
        "modes 1 and 5 rigid-body")]
