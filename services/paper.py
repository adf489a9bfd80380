"""`railsweep paper`: the paper's Figs. 3, 4, 6-10 and Tables 1-2 recomputed, with a report.

Every figure's data comes from studies run through the same embedded path as `railsweep run`
(coordinator, zenoh router, local workers, archive), Table 1 from the absorber modes in the
results document of Fig. 3 (`core.modes.absorber_modes`, rail fixed). The
report checks each finding of physics.md section 5 against the numbers computed here.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy.optimize import linear_sum_assignment
from scipy.signal import find_peaks

from core.metrics import ENERGY_REFERENCE, band_average, third_octave_centres
from core.modes import PAPER_TABLE1_HZ
from core.params import Bar
from services.plots import VariantSeries, energy_level_db, noise_reductions, read_variants

log = logging.getLogger(__name__)

PAPER_FIGSIZE_IN = (9.0, 10.0)
PAPER_DPI = 100

#: Table 2 of the paper: (case, bottom (width, height) m, I1 1e-8 m^4, upper (w, h) m, I2 1e-8 m^4),
#: one side of the rail web.
TABLE2 = (
    (1, (0.033, 0.027), 5.4, (0.03, 0.0127), 0.5),
    (2, (0.03, 0.03), 6.7, (0.03, 0.0127), 0.5),
    (3, (0.0225, 0.04), 12.0, (0.03, 0.0127), 0.5),
    (4, (0.03, 0.03), 6.7, (0.033, 0.012), 0.4),
    (5, (0.03, 0.03), 6.7, (0.03, 0.0127), 0.5),
    (6, (0.03, 0.03), 6.7, (0.017, 0.023), 1.7),
)


# --------------------------------------------------------------------------- the studies


@dataclass(frozen=True)
class PaperStudy:
    """One study behind a figure: its document and a legend label per variant (in order)."""

    key: str
    caption: str
    labels: tuple[str, ...]
    document: dict[str, Any]


def _section(wh: tuple[float, float]) -> dict[str, float]:
    return {"width": wh[0], "height": wh[1]}


def paper_studies(count: int = 800) -> list[PaperStudy]:
    """The studies of Figs. 3, 4 and 7-10 on `count` log-spaced frequencies from 50 to 3000 Hz."""
    freq = {"start": 50, "stop": 3000, "count": int(count), "spacing": "log"}
    beam = {"model": "beam", "length": 1.2}

    def study(key: str, caption: str, position: str,
              variants: Sequence[tuple[str, dict[str, Any]]]) -> PaperStudy:
        doc = {"name": f"paper-{key}", "absorber": beam, "excitation": {"position": position},
               "frequencies": freq, "outputs": {"absorber_modes": True},
               "variants": [{"name": label, **partial} for label, partial in variants]}
        return PaperStudy(key, caption, tuple(label for label, _ in variants), doc)

    with_without: list[tuple[str, dict[str, Any]]] = [
        ("without absorber", {"absorber": None}), ("with 1.2 m absorber", {"absorber": beam})]
    lengths: list[tuple[str, dict[str, Any]]] = [
        ("mass-spring model (1.2 m)", {"absorber": {"model": "rigid", "length": 1.2}})] + [
        (f"{length} m", {"absorber": {"model": "beam", "length": length}})
        for length in (0.6, 1.2, 2.4)]

    def sections(cases: Sequence[int]) -> list[tuple[str, dict[str, Any]]]:
        return [(f"case {case}", {"absorber": {**beam, "bottom": _section(b),
                                               "upper": _section(u)}})
                for case, b, _, u, _ in TABLE2 if case in cases]

    return [
        study("fig3", "unit force at mid-span (quarter of absorber)", "midspan", with_without),
        study("fig4", "unit force above a sleeper (middle of absorber)", "sleeper", with_without),
        study("fig7", "absorber length, force at mid-span", "midspan", lengths),
        study("fig8", "absorber length, force above a sleeper", "sleeper", lengths),
        study("fig9", "bottom-bar cross-section (Table 2 cases 1-3), force at mid-span",
              "midspan", sections((1, 2, 3))),
        study("fig10", "upper-bar cross-section (Table 2 cases 4-6), force at mid-span",
              "midspan", sections((4, 5, 6))),
    ]


def labelled_variants(study: PaperStudy, results: Mapping[str, Any]) -> list[VariantSeries]:
    """The study's variants from its results document, with the paper's labels."""
    variants = results.get("variants") or []
    if len(variants) != len(study.labels):
        raise ValueError(f"{study.key}: expected {len(study.labels)} variants in the results, "
                         f"got {len(variants)}")
    doc = dict(results)
    doc["variants"] = [{**v, "label": label} for v, label in zip(variants, study.labels,
                                                                   strict=True)]
    return read_variants(doc)


# --------------------------------------------------------------------------- figures and CSV


def _figure(nrows: int, ncols: int = 1) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=PAPER_FIGSIZE_IN, dpi=PAPER_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False, sharex=True)


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, format="png", dpi=PAPER_DPI)
    return path


_LEVEL = f"dB re {ENERGY_REFERENCE:g} m\u00b3 s\u207b\u00b2 N\u207b\u00b2"
_STYLES = [{"color": "k", "linestyle": ":"}, {"color": "C1", "linestyle": "-."},
           {"color": "C0", "linestyle": "-"}, {"color": "C2", "linestyle": "--"}]


def _axis(ax: Axes, ylabel: str, log_y: bool = False) -> None:
    ax.set_xscale("log")
    if log_y:
        ax.set_yscale("log")
    ax.set_xlim(50, 3000)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)


def figure_with_without(study: PaperStudy, variants: Sequence[VariantSeries], path: Path) -> Path:
    """Figs. 3/4: point receptance, decay rate and energy levels with and without absorber."""
    bare, treated = variants
    fig, axes = _figure(3)
    a, b, c = axes[:, 0]
    a.plot(bare.frequency_hz, np.abs(bare.point_receptance), "k--", label="rail without absorber")
    a.plot(treated.frequency_hz, np.abs(treated.point_receptance), "C0-",
           label="rail with absorber")
    _axis(a, "|point receptance|, m/N", log_y=True)
    a.set_title(f"{study.key.upper().replace('FIG', 'Fig. ')}: {study.caption}")
    a.legend(fontsize="small")
    for v, style in ((bare, "k--"), (treated, "C0-")):
        b.plot(v.frequency_hz, v.decay_rate_5span, style, label=f"DR\u2085, {v.label}")
        b.plot(v.frequency_hz, v.decay_rate_en15461, style, linewidth=0.7, alpha=0.6,
               label=f"EN 15461, {v.label}")
    _axis(b, "decay rate, dB/m")
    b.legend(fontsize="small", ncols=2)
    c.plot(treated.frequency_hz, energy_level_db(treated.energy["rail"]), "C0-",
           label="rail with absorber")
    c.plot(bare.frequency_hz, energy_level_db(bare.energy["rail"]), "k--",
           label="rail without absorber")
    c.plot(treated.frequency_hz, energy_level_db(treated.energy["upper_bar"]), "C3-.",
           label="upper mass-bar")
    c.plot(treated.frequency_hz, energy_level_db(treated.energy["bottom_bar"]), "C2:",
           label="bottom mass-bar")
    _axis(c, f"energy level, {_LEVEL}")
    c.set_xlabel("frequency, Hz")
    c.legend(fontsize="small")
    return _save(fig, path)


def figure_parametric(study: PaperStudy, variants: Sequence[VariantSeries], path: Path) -> Path:
    """Figs. 7-10: decay rate and energy of rail and bars for each variant."""
    fig, axes = _figure(4)
    ax_dr, ax_rail, ax_bottom, ax_upper = axes[:, 0]
    styles = _STYLES if len(variants) == 4 else _STYLES[:1] + _STYLES[2:] + _STYLES[1:2]
    for v, st in zip(variants, styles, strict=False):
        ax_dr.plot(v.frequency_hz, v.decay_rate_5span, label=v.label, **st)
        ax_rail.plot(v.frequency_hz, energy_level_db(v.energy["rail"]), label=v.label, **st)
        ax_bottom.plot(v.frequency_hz, energy_level_db(v.energy["bottom_bar"]), label=v.label,
                       **st)
        ax_upper.plot(v.frequency_hz, energy_level_db(v.energy["upper_bar"]), label=v.label, **st)
    ax_dr.set_title(f"{study.key.upper().replace('FIG', 'Fig. ')}: {study.caption}")
    _axis(ax_dr, "decay rate DR\u2085, dB/m")
    for ax, name in ((ax_rail, "rail"), (ax_bottom, "bottom mass-bar"),
                     (ax_upper, "upper mass-bar")):
        _axis(ax, f"{name} energy,\n{_LEVEL}")
    for hz in (1580.0, 1859.0):
        ax_bottom.axvline(hz, color="grey", linewidth=0.6)
        ax_upper.axvline(hz, color="grey", linewidth=0.6)
    ax_dr.legend(fontsize="small")
    ax_upper.set_xlabel("frequency, Hz (grey lines: 1580 and 1859 Hz, the paper's bending peaks)")
    return _save(fig, path)


def figure_rigid_bending(sleeper: VariantSeries, midspan: VariantSeries, path: Path,
                         at_hz: float = 697.0) -> Path:
    """Fig. 6: the bars' response split into rigid-body and bending energy, both forcings."""
    fig, axes = _figure(2, 2)
    for col, (v, where) in enumerate(((sleeper, "force above a sleeper"),
                                      (midspan, "force at mid-span"))):
        for row, bar in enumerate(("upper", "bottom")):
            ax = axes[row, col]
            ax.plot(v.frequency_hz, energy_level_db(v.split[f"{bar}_rigid"]), "C0--",
                    label="rigid body motion")
            ax.plot(v.frequency_hz, energy_level_db(v.split[f"{bar}_bending"]), "C3-",
                    linewidth=1.0, label="bending deformation")
            ax.axvline(at_hz, color="grey", linewidth=0.8)
            _axis(ax, f"{bar} mass-bar energy,\n{_LEVEL}")
            ax.set_title(f"({'abcd'[2 * row + col]}) {bar} mass-bar, {where}",
                         fontsize="medium")
            ax.legend(fontsize="small")
            if row == 1:
                ax.set_xlabel(f"frequency, Hz (grey line: {at_hz:g} Hz)")
    return _save(fig, path)


def figure_bar_shapes(study: PaperStudy, path: Path, at_hz: float = 697.0) -> Path:
    """Fig. 6 as printed: |displacement| along the bars at `at_hz`, rigid-body vs bending part.

    The absorber nearest the load (the middle of an absorber above a sleeper, its quarter at
    mid-span) of the study's 1.2 m beam variant, from `core.solver.absorber_field`.
    """
    from core.solver import absorber_field
    from schemas.study import StudyRequest

    request = StudyRequest.model_validate(study.document)
    track, _, _ = request.resolve()[1].to_core()
    fig = Figure(figsize=PAPER_FIGSIZE_IN, dpi=PAPER_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, squeeze=False, sharex=True)
    for col, (z, where) in enumerate(((0.0, "force above a sleeper"),
                                      (0.5 * track.sleeper_spacing, "force at mid-span"))):
        field = absorber_field(track, [at_hz], z)
        for row, bar in enumerate(("upper", "bottom")):
            ax = axes[row, col]
            ax.plot(field.z, np.abs(getattr(field, f"{bar}_bending")[0]), "C3-o", markersize=3,
                    linewidth=1.0, label="bending deformation")
            ax.plot(field.z, np.abs(getattr(field, f"{bar}_rigid")[0]), "C0--",
                    label="rigid body motion")
            ax.set_ylabel(f"|{bar} bar displacement|, m/N")
            ax.grid(True, alpha=0.3)
            ax.set_title(f"({'abcd'[2 * row + col]}) {bar} mass-bar, {where}", fontsize="medium")
            ax.legend(fontsize="small")
            if row == 1:
                ax.set_xlabel(f"position along the absorber, m (centre at z = {field.centre:g} m; "
                              f"{at_hz:g} Hz)")
    return _save(fig, path)


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    """A CSV file with a header row."""
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([_csv_value(x) for x in row])
    return path


def _csv_value(x: Any) -> Any:
    if isinstance(x, float | np.floating):
        return "" if not math.isfinite(float(x)) else f"{float(x):.6g}"
    return x


def figure_csv(variants: Sequence[VariantSeries], path: Path) -> Path:
    """Per frequency: receptance, decay rates and energy levels (dB) of every variant."""
    f = variants[0].frequency_hz
    header = ["frequency_hz"]
    cols: list[np.ndarray] = []
    for v in variants:
        tag = v.label.replace(" ", "_")
        parts = {"receptance_abs_m_per_n": np.abs(v.point_receptance),
                 "receptance_phase_deg": np.degrees(np.angle(v.point_receptance)),
                 "dr5_db_per_m": v.decay_rate_5span, "dr_en15461_db_per_m": v.decay_rate_en15461}
        for key in ("rail", "bottom_bar", "upper_bar"):
            if v.has_absorber or key == "rail":
                parts[f"{key}_energy_db"] = energy_level_db(v.energy[key])
        for key, arr in v.split.items():
            if v.has_absorber:
                parts[f"{key}_energy_db"] = energy_level_db(arr)
        for name, arr in parts.items():
            if arr is not None:
                header.append(f"{tag}:{name}")
                cols.append(np.asarray(arr, dtype=float))
    rows = [[f[i], *(c[i] for c in cols)] for i in range(f.size)]
    return write_csv(path, header, rows)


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


def _near(f: np.ndarray, hz: float) -> int:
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
    ok = all(v is not None and abs(v - hz) / hz <= 0.25 for hz, v in found.items())
    out = [Finding("Receptance resonances near 80 Hz (track on ballast), 500 Hz (rail on pads), "
                   "1100 Hz (pinned-pinned) [bare track, mid-span force]",
                   ", ".join(f"{_fmt_hz(v)} (paper {hz} Hz)" for hz, v in found.items()), ok,
                   "a local maximum of |receptance| within 25 % of each")]
    pp_peak = found[1100]
    sl_mag = np.abs(bare_sl.point_receptance)
    pp_dip = _dip_in(bare_sl.frequency_hz, sl_mag, 900, 1300)
    out.append(Finding(
        "Pinned-pinned: a peak for mid-span forcing, a dip above a sleeper [bare track]",
        f"mid-span peak at {_fmt_hz(pp_peak)}; above-sleeper dip at {_fmt_hz(pp_dip)}",
        pp_peak is not None and pp_dip is not None,
        "a local maximum (mid-span) and a local minimum (sleeper) of |receptance| in 900-1300 Hz"))
    if pp_peak is not None:
        i = _near(f, pp_peak)
        drop = 20 * math.log10(mag[i] / abs(abs_mid.point_receptance[i]))
        abs_peak = _peak_in(f, np.abs(abs_mid.point_receptance), pp_peak * 0.9, pp_peak * 1.1)
        height = (20 * math.log10(mag[i] / np.median(mag[_band(f, 800, 1300)])))
        out.append(Finding(
            "The absorber suppresses the pinned-pinned peak [mid-span force]",
            f"at {pp_peak:.0f} Hz the receptance with absorber is {drop:.1f} dB below the bare "
            f"track's (bare peak {height:.1f} dB above its 800-1300 Hz median); with absorber "
            f"{'a local peak remains at ' + _fmt_hz(abs_peak) if abs_peak else 'no local peak'}"
            " within +-10 %", drop >= 3.0,
            "receptance with absorber at least 3 dB below the bare track's at its peak"))
    return out


def decay_findings(fig3: Sequence[VariantSeries], fig4: Sequence[VariantSeries]
                   ) -> list[Finding]:
    """DR peak near 20 dB/m around 300 Hz; DR rises and rail energy falls over 600-1100 Hz."""
    out = []
    for name, (bare, treated) in (("mid-span", fig3), ("above a sleeper", fig4)):
        f = bare.frequency_hz
        sel = _band(f, 200, 450)
        peaks = []
        for v in (bare, treated):
            dr = _dr5(v)
            i = int(np.argmax(np.where(sel, dr, -np.inf)))
            peaks.append((float(dr[i]), float(f[i])))
        ok = all(12 <= p <= 30 and 200 <= hz <= 400 for p, hz in peaks)
        out.append(Finding(
            f"Decay rate peaks near 20 dB/m around 300 Hz, with and without absorber "
            f"[{name}, DR\u2085]",
            f"without: {peaks[0][0]:.1f} dB/m at {peaks[0][1]:.0f} Hz; with: {peaks[1][0]:.1f} "
            f"dB/m at {peaks[1][1]:.0f} Hz", ok,
            "both maxima over 200-450 Hz within 12-30 dB/m at 200-400 Hz"))
        sel = _band(f, 600, 1100)
        dr_bare = float(np.mean(_dr5(bare)[sel]))
        dr_abs = float(np.mean(_dr5(treated)[sel]))
        out.append(Finding(
            f"With the absorber the decay rate rises markedly over 600-1100 Hz [{name}]",
            f"mean DR\u2085 over 600-1100 Hz: {dr_bare:.2f} dB/m without, {dr_abs:.2f} dB/m "
            f"with ({dr_abs / dr_bare:.1f}x)", dr_abs >= 2 * dr_bare,
            "mean DR\u2085 at least doubled"))
        e_bare = float(np.mean(bare.energy["rail"][sel]))
        e_abs = float(np.mean(treated.energy["rail"][sel]))
        drop = 10 * math.log10(e_bare / e_abs)
        out.append(Finding(
            f"... and the rail energy falls there [{name}]",
            f"mean rail energy over 600-1100 Hz {drop:.1f} dB lower with the absorber",
            drop >= 3.0, "at least 3 dB lower"))
    return out


def bar_energy_findings(fig3: Sequence[VariantSeries], fig4: Sequence[VariantSeries]
                        ) -> list[Finding]:
    """Upper bar above the rail up to ~300 Hz and below it above; bottom bar far above ~700 Hz."""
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
        ok = (below_from is not None and 200 <= below_from <= 600 and frac_above_low > 0.8
              and frac_below_high > 0.95)
        out.append(Finding(
            f"Upper-bar energy above the rail's up to about 300 Hz, below it at higher "
            f"frequencies [{name}]",
            f"upper bar above the rail at {100 * frac_above_low:.0f} % of frequencies <= 250 Hz; "
            f"below it from {_fmt_hz(below_from)} on ({100 * frac_below_high:.0f} % of "
            f"frequencies >= 450 Hz)", ok,
            "upper above rail at > 80 % of f <= 250 Hz, below at > 95 % of f >= 450 Hz, "
            "last crossing in 200-600 Hz"))
        i = _near(f, 697.0)
        d = float(energy_level_db(v.energy["bottom_bar"])[i] - energy_level_db(v.energy["rail"])[i])
        sel = _band(f, 600, 800)
        dmax = float(np.max(energy_level_db(v.energy["bottom_bar"][sel])
                            - energy_level_db(v.energy["rail"][sel])))
        out.append(Finding(
            f"Bottom-bar energy far above the rail's near the second rigid-body resonance "
            f"(~700 Hz) [{name}]",
            f"bottom bar {d:.1f} dB above the rail at {f[i]:.0f} Hz (at most {dmax:.1f} dB over "
            "600-800 Hz)", d >= 6.0, "at least 6 dB above the rail at 697 Hz"))
    return out


def rigid_findings(fig3: Sequence[VariantSeries], fig4: Sequence[VariantSeries]
                   ) -> list[Finding]:
    """Rigid-body motion dominates the absorber's response (Fig. 6, at 697 Hz and overall)."""
    parts = []
    worst = math.inf
    for name, (_, v) in (("sleeper", fig4), ("mid-span", fig3)):
        i = _near(v.frequency_hz, 697.0)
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
        f"{100 * dr_spread:.0f} % of its mean", rail_spread <= 3.0 and dr_spread <= 0.3,
        "band rail-energy spread <= 3 dB and band DR\u2085 spread <= 30 % of the mean")]


def bending_peak_findings(fig7: Sequence[VariantSeries], fig8: Sequence[VariantSeries]
                          ) -> list[Finding]:
    """Bending modes add peaks to the bars' energy, e.g. at 1580 and 1859 Hz for 1.2 m."""
    out = []
    for name, variants in (("mid-span", fig7), ("above a sleeper", fig8)):
        rigid, _, beam12, _ = variants
        found = []
        for hz in (1580.0, 1859.0):
            best = None
            for key in ("bottom_bar", "upper_bar"):
                p = _peak_in(beam12.frequency_hz, beam12.energy[key], 0.95 * hz, 1.05 * hz)
                if p is not None and (best is None or abs(p - hz) < abs(best[0] - hz)):
                    best = (p, key)
            found.append((hz, best))
        rigid_peaks = sum(
            _peak_in(rigid.frequency_hz, rigid.energy[k], 1400, 2100) is not None
            for k in ("bottom_bar", "upper_bar"))
        text = "; ".join(
            f"{hz:.0f} Hz: " + (f"peak at {b[0]:.0f} Hz ({b[1].replace('_', ' ')})" if b else
                                "no peak within 5 %") for hz, b in found)
        text += (f"; mass-spring model: {'no' if rigid_peaks == 0 else rigid_peaks} bar-energy "
                 "peak(s) over 1400-2100 Hz")
        out.append(Finding(
            f"Bending modes add peaks to the bars' energy, e.g. 1580 and 1859 Hz for 1.2 m "
            f"[{name}]", text, all(b is not None for _, b in found),
            "a local maximum of a bar's energy within 5 % of both, 1.2 m beam model"))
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


def table1(modes: Mapping[str, Sequence[Any]]) -> tuple[list[list[Any]], list[list[Any]]]:
    """Rail-fixed modes of the 1.2 m absorber matched to the paper's Table 1.

    `modes` is a variant's `absorber_modes` of the results document (frequency_hz, bar, kind,
    rigid). Returns one row per paper value (mode, paper Hz, nearest computed Hz and its
    difference %, then the one-to-one match: computed Hz, difference %, bar, kind), where the
    one-to-one match gives each listed value a distinct computed mode with the least total relative
    difference; and one row per computed mode up to 2200 Hz (index, Hz, bar, kind, rigid).
    """
    f = np.asarray(modes["frequency_hz"], dtype=float)
    bar, kind, rigid = list(modes["bar"]), list(modes["kind"]), list(modes["rigid"])
    paper = PAPER_TABLE1_HZ
    cost = np.abs(f[None, :] - paper[:, None]) / paper[:, None]
    rows_i, cols_j = linear_sum_assignment(cost)
    assigned = dict(zip(rows_i.tolist(), cols_j.tolist(), strict=True))
    matched = []
    for i, hz in enumerate(paper):
        near = _near(f, hz)
        j = assigned[i]
        matched.append([i + 1, hz, round(float(f[near]), 1),
                        round(100 * (f[near] - hz) / hz, 2), round(float(f[j]), 1),
                        round(100 * (f[j] - hz) / hz, 2), bar[j], kind[j]])
    computed = [[j + 1, round(float(f[j]), 1), bar[j], kind[j], bool(rigid[j])]
                for j in range(f.size) if f[j] <= 2200]
    return matched, computed


TABLE1_HEADER = ["mode", "paper_hz", "nearest_hz", "nearest_diff_percent", "one_to_one_hz",
                 "one_to_one_diff_percent", "bar", "kind"]


def table2_rows() -> list[list[Any]]:
    """Table 2 with the bars' properties computed from the sections (both sides of the web)."""
    rows = []
    for case, bottom, i1, upper, i2 in TABLE2:
        b = Bar.from_section(*bottom)
        u = Bar.from_section(*upper)
        rows.append([case, f"{bottom[0]}x{bottom[1]}", i1, bottom[0] * bottom[1] ** 3 / 12 * 1e8,
                     b.bending_stiffness, b.mass_per_length, f"{upper[0]}x{upper[1]}", i2,
                     upper[0] * upper[1] ** 3 / 12 * 1e8, u.bending_stiffness,
                     u.mass_per_length])
    return rows


TABLE2_HEADER = ["case", "bottom w x h (m)", "I1 paper (1e-8 m^4)", "I1 computed (1e-8 m^4)",
                 "EI1 both sides (N m^2)", "rhoA1 both sides (kg/m)", "upper w x h (m)",
                 "I2 paper (1e-8 m^4)", "I2 computed (1e-8 m^4)", "EI2 both sides (N m^2)",
                 "rhoA2 both sides (kg/m)"]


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
        "2200 Hz", bool(near.max() <= 5.0 and rigid_ok),
        "every listed value within 5 % of a computed mode; modes 1 and 5 rigid-body")]


# --------------------------------------------------------------------------- report


def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def cell(x: Any) -> str:
        if isinstance(x, float | np.floating):
            return "" if not math.isfinite(float(x)) else f"{float(x):.4g}"
        return str(x).replace("|", "\\|")
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


def write_report(path: Path, findings: Sequence[Finding], *, count: int,
                 sleepers_each_side: Any, table1_matched: Sequence[Sequence[Any]],
                 table1_computed: Sequence[Sequence[Any]], table2: Sequence[Sequence[Any]],
                 noise_rows: Sequence[Sequence[Any]], files: Sequence[Path]) -> Path:
    """DIR/report.md: findings with our numbers, tables, and the files written."""
    held = sum(f.holds for f in findings)
    parts = [
        "# Liu, Wu & Li (2009) reproduced by railsweep",
        "",
        f"Every figure recomputed through the embedded coordinator, zenoh router and local "
        f"workers (the `railsweep run` path) on {count} log-spaced frequencies from 50 to 3000 "
        f"Hz, track with {sleepers_each_side} sleepers each side of the load, the paper's "
        f"parameter values (physics.md section 1). Energy levels are dB re "
        f"{ENERGY_REFERENCE:g} m^3 s^-2 N^-2 (velocity reference 1e-9 m/s). Table 1 from the "
        "rail-fixed eigenproblem in the same results (`absorber_modes` of the Fig. 3 absorber "
        "variant).",
        "",
        f"## Findings (physics.md section 5): {held} of {len(findings)} hold",
        "",
        _md_table(["finding of the paper", "computed here", "holds", "criterion"],
                  [[f.claim, f.computed, "yes" if f.holds else "**no**", f.criterion]
                   for f in findings]),
        "",
        "## Table 1: natural frequencies of the 1.2 m absorber, rail fixed",
        "",
        "Each listed value matched to the nearest computed mode, and one-to-one (each listed "
        "value a distinct computed mode, least total relative difference):",
        "",
        _md_table(["mode", "paper (Hz)", "nearest (Hz)", "diff. (%)", "one-to-one (Hz)",
                   "diff. (%)", "bar", "kind (one-to-one)"], table1_matched),
        "",
        "Every computed mode up to 2200 Hz with its classification (which bar carries most of "
        "the modal mass; dominant free-free component):",
        "",
        _md_table(["#", "Hz", "bar", "kind", "rigid"], table1_computed),
        "",
        "Computed modes below 2200 Hz that the one-to-one match leaves out: "
        + (", ".join(f"{row[1]:.1f} Hz ({row[2]} {row[3]})" for row in table1_computed
                     if row[1] not in {m[4] for m in table1_matched}) or "none") + ". "
        "They sit next to a listed value (the rigid rotation and first bending modes of each bar "
        "lie within a few percent of its rigid translation), which is why the paper's list looks "
        "incomplete: a closely spaced pair or triple appears in it once. The paper's ANSYS model "
        "is a meshed double beam, ours a free-free modal expansion with discrete springs at "
        "(j - 1/2) d; that moves single values by a few percent at most.",
        "",
        "## Table 2: cross-sections (one side of the web), bar properties (both sides)",
        "",
        _md_table(TABLE2_HEADER, table2),
        "",
        "## Estimated rail-noise reduction per one-third-octave band (dB)",
        "",
        "Rail radiation taken proportional to the rail's mean-square velocity: 10 log10 of the "
        "band-mean rail energy without over with the 1.2 m absorber; overall: the same over the "
        "sum of the band means (every band weighted equally, as for a pink force spectrum; no "
        "A-weighting).",
        "",
        _md_table(["band (Hz)", "mid-span force", "above a sleeper"], noise_rows),
        "",
        "## Files",
        "",
        *[f"- `{p.name}`" for p in files],
        "",
    ]
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


# --------------------------------------------------------------------------- driver


Runner = Callable[[PaperStudy], Mapping[str, Any]]


def analyse(results: Mapping[str, Mapping[str, Any]], out_dir: Path, *, count: int
            ) -> Path:
    """Figures, CSVs, tables and report.md from the results documents of `paper_studies()`."""
    from services.plots import plot_quantity

    out_dir.mkdir(parents=True, exist_ok=True)
    studies = {s.key: s for s in paper_studies(count)}
    v = {key: labelled_variants(studies[key], results[key]) for key in studies}
    files: list[Path] = []
    for key in ("fig3", "fig4"):
        files.append(figure_with_without(studies[key], v[key], out_dir / f"{key}.png"))
        files.append(figure_csv(v[key], out_dir / f"{key}.csv"))
    files.append(figure_rigid_bending(v["fig4"][1], v["fig3"][1], out_dir / "fig6.png"))
    files.append(figure_csv([v["fig4"][1], v["fig3"][1]], out_dir / "fig6.csv"))
    files.append(figure_bar_shapes(studies["fig3"], out_dir / "fig6_shapes.png"))
    for key in ("fig7", "fig8", "fig9", "fig10"):
        files.append(figure_parametric(studies[key], v[key], out_dir / f"{key}.png"))
        files.append(figure_csv(v[key], out_dir / f"{key}.csv"))
    for key, where in (("fig3", "midspan"), ("fig4", "sleeper")):
        path = out_dir / f"noise_reduction_{where}.png"
        path.write_bytes(plot_quantity(results[key], "noise_reduction"))
        files.append(path)

    treated = results["fig3"]["variants"][1]
    if not treated.get("absorber_modes"):
        raise ValueError("fig3: the results document has no absorber_modes for the absorber")
    matched, computed = table1(treated["absorber_modes"])
    files.append(write_csv(out_dir / "table1.csv", TABLE1_HEADER, matched))
    files.append(write_csv(out_dir / "table1_all_modes.csv",
                           ["index", "frequency_hz", "bar", "kind", "rigid"], computed))
    t2 = table2_rows()
    files.append(write_csv(out_dir / "table2.csv", TABLE2_HEADER, t2))

    findings = [*receptance_findings(v["fig3"], v["fig4"]),
                *decay_findings(v["fig3"], v["fig4"]),
                *bar_energy_findings(v["fig3"], v["fig4"]),
                *rigid_findings(v["fig3"], v["fig4"]),
                *spread_findings(studies["fig7"], v["fig7"], "Absorber length (and the "
                                 "mass-spring model)"),
                *spread_findings(studies["fig8"], v["fig8"], "Absorber length (and the "
                                 "mass-spring model)"),
                *spread_findings(studies["fig9"], v["fig9"], "Bottom-bar cross-section"),
                *spread_findings(studies["fig10"], v["fig10"], "Upper-bar cross-section"),
                *bending_peak_findings(v["fig7"], v["fig8"]),
                *table1_findings(matched, computed)]
    noise, noise_rows = noise_findings(v["fig3"], v["fig4"])
    findings += noise
    files.append(write_csv(out_dir / "noise_reduction.csv",
                           ["band_hz", "midspan_db", "sleeper_db"], noise_rows))
    track = ((results["fig3"]["variants"][0].get("parameters") or {}).get("track") or {})
    report = out_dir / "report.md"
    write_report(report, findings, count=count,
                 sleepers_each_side=track.get("sleepers_each_side", "the default number of"),
                 table1_matched=matched, table1_computed=computed, table2=t2,
                 noise_rows=noise_rows, files=[*files, report])
    for f in findings:
        log.info("finding %s: %s -> %s", "holds" if f.holds else "FAILS", f.claim, f.computed)
    return report


def reproduce_paper(settings: Any, out_dir: Path, *, progress: bool = True,
                    count: int = 800) -> Path:
    """Run every paper study through the embedded path, then write figures, CSVs and report.md."""
    from schemas.study import StudyRequest
    from services.cli import run_on
    from services.embedded import EmbeddedService

    out_dir = Path(out_dir)
    studies_dir = out_dir / "studies"
    results: dict[str, dict[str, Any]] = {}
    with EmbeddedService(settings) as coord:
        for study in paper_studies(count):
            request = StudyRequest.model_validate(study.document)
            outputs = run_on(coord, request, studies_dir, plots=False, progress=progress)
            results[study.key] = json.loads(outputs.results.read_text(encoding="utf-8"))
    return analyse(results, out_dir, count=count)
