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

from core.metrics import band_average, third_octave_centres
from services.paper.studies import PaperStudy
from services.results.analysis import energy_level_db, noise_reductions
from services.results.series import VariantSeries

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Criteria:
    """The tolerances each finding is held to (Hz, dB, dB/m, fractions)."""

    resonance_tolerance: float = 0.25  # relative distance of each receptance peak to the paper's
    pinned_pinned_drop_db: float = 3.0  # receptance drop at the bare pinned-pinned peak
    dr_peak_db_per_m: tuple[float, float] = (12, 30)  # DR5 maximum over 200-450 Hz ...
    dr_peak_hz: tuple[float, float] = (200, 400)  # ... and where it lies
    dr_rise_factor: float = 2.0  # mean DR5 over 600-1100 Hz, with / without absorber
    rail_energy_drop_db: float = 3.0  # mean rail energy over 600-1100 Hz, without / with
    upper_above_fraction: float = 0.8  # upper bar above the rail at f <= 250 Hz
    upper_below_fraction: float = 0.95  # upper bar below the rail at f >= 450 Hz
    upper_crossing_hz: tuple[float, float] = (200, 600)  # last upper/rail crossing
    bottom_above_db: float = 6.0  # bottom bar over the rail at 697 Hz
    spread_rail_db: float = 3.0  # rail-energy spread between variants, one-third-octave bands
    spread_dr_fraction: float = 0.3  # band DR5 spread between variants, of its mean
    bending_peak_tolerance: float = 0.05  # bar-energy peaks near 1580 and 1859 Hz
    table1_tolerance_percent: float = 5.0  # each Table 1 value to its nearest computed mode


CRITERIA = Criteria()


# --------------------------------------------------------------------------- findings


@dataclass(frozen=True)
class Finding:
    """One finding of the paper, the number we computed for it and whether it holds."""

    claim: str
    computed: str
    holds: bool
    criterion: str = ""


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
    found = {hz: _peak_in(f, mag, lo, hi)
             for hz, lo, hi in ((80, 50, 150), (500, 300, 800), (1100, 900, 1300))}
    c = CRITERIA
    ok = all(v is not None and abs(v - hz) / hz <= c.resonance_tolerance for hz, v in found.items())
    out = [Finding("Receptance resonances near 80 Hz (track on ballast), 500 Hz (rail on pads), "
                   "1100 Hz (pinned-pinned) [bare track, mid-span force]",
                   ", ".join(f"{_fmt_hz(v)} (paper {hz} Hz)" for hz, v in found.items()), ok,
                   f"a local maximum of |receptance| within {100 * c.resonance_tolerance:g} % "
                   "of each")]
    pp_peak = found[1100]
    sl_mag = np.abs(bare_sl.point_receptance)
    pp_dip = _dip_in(bare_sl.frequency_hz, sl_mag, 900, 1300)
    out.append(Finding(
        "Pinned-pinned: a peak for mid-span forcing, a dip above a sleeper [bare track]",
        f"mid-span peak at {_fmt_hz(pp_peak)}; above-sleeper dip at {_fmt_hz(pp_dip)}",
        pp_peak is not None and pp_dip is not None,
        "a local maximum (mid-span) and a local minimum (sleeper) of |receptance| in 900-1300 Hz"))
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
            f"receptance with absorber at least {c.pinned_pinned_drop_db:g} dB below the bare "
            "track's at its peak"))
    return out


def decay_findings(fig3: Sequence[VariantSeries], fig4: Sequence[VariantSeries]
                   ) -> list[Finding]:
    """DR peak near 20 dB/m around 300 Hz; DR rises and rail energy falls over 600-1100 Hz."""
    c = CRITERIA
    (p_lo, p_hi), (hz_lo, hz_hi) = c.dr_peak_db_per_m, c.dr_peak_hz
    out = []
    for name, (bare, treated) in (("mid-span", fig3), ("above a sleeper", fig4)):
        f = bare.frequency_hz
        sel = _band(f, 200, 450)
        peaks = []
        for v in (bare, treated):
            dr = _dr5(v)
            i = int(np.argmax(np.where(sel, dr, -np.inf)))
            peaks.append((float(dr[i]), float(f[i])))
        ok = all(p_lo <= p <= p_hi and hz_lo <= hz <= hz_hi for p, hz in peaks)
        out.append(Finding(
            f"Decay rate peaks near 20 dB/m around 300 Hz, with and without absorber "
            f"[{name}, DR\u2085]",
            f"without: {peaks[0][0]:.1f} dB/m at {peaks[0][1]:.0f} Hz; with: {peaks[1][0]:.1f} "
            f"dB/m at {peaks[1][1]:.0f} Hz", ok,
            f"both maxima over 200-450 Hz within {p_lo:g}-{p_hi:g} dB/m at {hz_lo:g}-{hz_hi:g} Hz"))
        sel = _band(f, 600, 1100)
        dr_bare = float(np.mean(_dr5(bare)[sel]))
        dr_abs = float(np.mean(_dr5(treated)[sel]))
        out.append(Finding(
            f"With the absorber the decay rate rises markedly over 600-1100 Hz [{name}]",
            f"mean DR\u2085 over 600-1100 Hz: {dr_bare:.2f} dB/m without, {dr_abs:.2f} dB/m "
            f"with ({dr_abs / dr_bare:.1f}x)", dr_abs >= c.dr_rise_factor * dr_bare,
            "mean DR\u2085 at least " + ("doubled" if c.dr_rise_factor == 2
                                        else f"{c.dr_rise_factor:g} times as high")))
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
        frac_above_low = float(np.mean(above[f <= 250]))
        frac_below_high = float(np.mean(~above[f >= 450]))
        ok = (below_from is not None and x_lo <= below_from <= x_hi
              and frac_above_low > c.upper_above_fraction
              and frac_below_high > c.upper_below_fraction)
        out.append(Finding(
            f"Upper-bar energy above the rail's up to about 300 Hz, below it at higher "
            f"frequencies [{name}]",
            f"upper bar above the rail at {100 * frac_above_low:.0f} % of frequencies <= 250 Hz; "
            f"below it from {_fmt_hz(below_from)} on ({100 * frac_below_high:.0f} % of "
            f"frequencies >= 450 Hz)", ok,
            f"upper above rail at > {100 * c.upper_above_fraction:g} % of f <= 250 Hz, below at "
            f"> {100 * c.upper_below_fraction:g} % of f >= 450 Hz, last crossing in "
            f"{x_lo:g}-{x_hi:g} Hz"))
        i = nearest_index(f, 697.0)
        d = float(energy_level_db(v.energy["bottom_bar"])[i] - energy_level_db(v.energy["rail"])[i])
        sel = _band(f, 600, 800)
        dmax = float(np.max(energy_level_db(v.energy["bottom_bar"][sel])
                            - energy_level_db(v.energy["rail"][sel])))
        out.append(Finding(
            f"Bottom-bar energy far above the rail's near the second rigid-body resonance "
            f"(~700 Hz) [{name}]",
            f"bottom bar {d:.1f} dB above the rail at {f[i]:.0f} Hz (at most {dmax:.1f} dB over "
            "600-800 Hz)", d >= c.bottom_above_db,
            f"at least {c.bottom_above_db:g} dB above the rail at 697 Hz"))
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
        f"{total['bottom']:.1f} dB" + crossover, worst > 0,
        "rigid-body energy above bending energy for both bars and forcings at 697 Hz")]


def _band_levels(v: VariantSeries, key: str, centres: np.ndarray) -> np.ndarray:
    return 10 * np.log10(band_average(v.frequency_hz, v.energy[key], centres))


def spread_findings(study: PaperStudy, variants: Sequence[VariantSeries],
                    what: str) -> list[Finding]:
    """Decay rate and rail energy barely change between the variants of a parametric study."""
    f = variants[0].frequency_hz
    centres = third_octave_centres(63, 2500)
    rail = np.array([_band_levels(v, "rail", centres) for v in variants])
    dr = np.array([band_average(f, _dr5(v), centres) for v in variants])
    rail_spread = float(np.nanmax(rail.max(axis=0) - rail.min(axis=0)))
    rel_dr = (dr.max(axis=0) - dr.min(axis=0)) / np.nanmean(dr, axis=0)
    dr_spread = float(np.nanmax(rel_dr))
    iband = int(np.nanargmax(rail.max(axis=0) - rail.min(axis=0)))
    return [Finding(
        f"{what} barely changes decay rate and rail energy "
        f"[{study.key}: {', '.join(study.labels)}]",
        f"largest spread between variants over the 63-2500 Hz one-third-octave bands: rail "
        f"energy {rail_spread:.1f} dB (in the {centres[iband]:g} Hz band), band-mean DR\u2085 "
        f"{100 * dr_spread:.0f} % of its mean",
        rail_spread <= CRITERIA.spread_rail_db and dr_spread <= CRITERIA.spread_dr_fraction,
        f"band rail-energy spread <= {CRITERIA.spread_rail_db:g} dB and band DR\u2085 spread "
        f"<= {100 * CRITERIA.spread_dr_fraction:g} % of the mean")]


def bending_peak_findings(fig7: Sequence[VariantSeries], fig8: Sequence[VariantSeries]
                          ) -> list[Finding]:
    """Bending modes add peaks to the bars' energy, e.g. at 1580 and 1859 Hz for 1.2 m."""
    tol = CRITERIA.bending_peak_tolerance
    out = []
    for name, variants in (("mid-span", fig7), ("above a sleeper", fig8)):
        rigid, _, beam12, _ = variants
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
                                f"no peak within {100 * tol:g} %") for hz, b in found)
        text += (f"; mass-spring model: {'no' if rigid_peaks == 0 else rigid_peaks} bar-energy "
                 "peak(s) over 1400-2100 Hz")
        out.append(Finding(
            f"Bending modes add peaks to the bars' energy, e.g. 1580 and 1859 Hz for 1.2 m "
            f"[{name}]", text, all(b is not None for _, b in found),
            f"a local maximum of a bar's energy within {100 * tol:g} % of both, 1.2 m beam "
            "model"))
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
