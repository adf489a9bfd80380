"""Standard plots of a results document (matplotlib, Agg, no pyplot state): PNG bytes or files.

Every plot overlays the variants of the study, each named in the legend by what makes it differ
from the others (e.g. ``absorber.length=0.6``), so a parametric study reads at a glance.

Drawn for speed (the six standard plots of a run in well under a second): fixed margins in
inches instead of a layout pass at draw time, the legend in a bottom margin sized by its rows,
fixed tick locations limited to the data (matplotlib makes one costly Tick object per location,
visible or not), one Line2D per curve and the Agg canvas directly.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import rc_context
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

from core.metrics import ENERGY_REFERENCE, NOMINAL_THIRD_OCTAVES
from services.results.analysis import (
    band_means,
    bands_in,
    energy_level_db,
    iso3095_curve,
    noise_reductions,
)
from services.results.series import QuantityUnavailable, VariantSeries, read_variants

FIGSIZE_IN = (9.0, 6.0)
DPI = 100
#: Pixel size (width, height) of every PNG written here.
PNG_SIZE = (int(FIGSIZE_IN[0] * DPI), int(FIGSIZE_IN[1] * DPI))

#: Fixed margins (inches) around the axes: the y tick labels and label, the suptitle.
MARGIN_LEFT_IN, MARGIN_RIGHT_IN, MARGIN_TOP_IN = 0.95, 0.25, 0.55
#: Below the lowest axes: its x tick labels and x label (more for rotated band labels).
X_LABELS_IN = 0.6
#: Height of one legend row (fontsize "small") and the legend's distance from the bottom edge.
LEGEND_ROW_IN, LEGEND_PAD_IN = 0.2, 0.08
#: Gap between stacked axes: room for a panel's title.
PANEL_GAP_IN = 0.4


_ENERGY_UNIT = "m\u00b3 s\u207b\u00b2 N\u207b\u00b2"


#: What each standard plot shows, in its title after the study's name.
TITLES = {
    "receptance": "point receptance at the force, magnitude and phase",
    "transfer_receptance": "transfer receptance from the force to points along the rail",
    "decay_rate": "track decay rate: DR\u2085 (5 spans, the paper's) and EN 15461",
    "decay_rate_bands": "track decay rate per one-third-octave band against ISO 3095",
    "energy": "vibration energy of the rail and of the absorber's bars",
    "energy_bands": "vibration energy per one-third-octave band",
    "rigid_bending": "absorber bar energy: rigid-body motion (modes 1-2) and bending",
    "noise_reduction": "estimated rail-noise reduction by the absorber",
}
#: Labelled frequency ticks: octave-band centres (IEC 61260), the third octaves between as
#: unlabelled minor ticks.
OCTAVE_CENTRES_HZ = (16, 31.5, 63, 125, 250, 500, 1000, 2000, 4000, 8000, 16000)


class UnknownQuantity(KeyError):
    """The plot name is not one of QUANTITIES."""


def hz_label(f: float) -> str:
    """A frequency tick label: 63, 125, 500, 1k, 2k, 31.5, 1.25k."""
    if f >= 1000:
        return f"{f / 1000:g}k"
    return f"{f:g}"


def _within(ticks: Iterable[float], lo: float, hi: float, margin: float = 1.3) -> list[float]:
    """The ticks within [lo / margin, hi * margin] (all of them when the range is not finite)."""
    ticks = [float(t) for t in ticks]
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
        return ticks
    return [t for t in ticks if lo / margin <= t <= hi * margin]


def frequency_axis(ax: Axes, third_octaves: str = "ticks") -> None:
    """Log frequency axis labelled at the octave-band centres (63, 125, ..., 1k, 2k, 4k);
    limited to the data drawn so far.

    The one-third-octave centres are minor ticks, or with ``third_octaves="lines"`` faint grid
    lines of one LineCollection (much cheaper to draw than ~20 minor Tick objects an axes).
    """
    lo, hi = ax.dataLim.intervalx if ax.has_data() else (np.nan, np.nan)
    ax.set_xscale("log")
    ax.xaxis.set_major_locator(FixedLocator(_within(OCTAVE_CENTRES_HZ, lo, hi)))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda f, _pos: hz_label(f)))
    thirds = _within(NOMINAL_THIRD_OCTAVES, lo, hi)
    if third_octaves == "lines":
        ax.xaxis.set_minor_locator(FixedLocator([]))
        lines = LineCollection([[(f, 0.0), (f, 1.0)] for f in thirds], colors="k",
                               linewidths=0.6, alpha=0.1, transform=ax.get_xaxis_transform(),
                               zorder=0.5)
        ax.add_collection(lines, autolim=False)
    else:
        ax.xaxis.set_minor_locator(FixedLocator(thirds))
    ax.xaxis.set_minor_formatter(NullFormatter())


# --------------------------------------------------------------------------- drawing


def _new_figure(nrows: int = 1) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI)  # no layout engine: margins are fixed
    FigureCanvasAgg(fig)
    # titles at a fixed height (no top tick labels to clear): no title placement pass per draw
    with rc_context({"axes.titley": 1.0}):
        axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    _place(fig, nrows)
    return fig, list(axes)


def _place(fig: Figure, nrows: int, legend_rows: int = 0, x_labels_in: float = X_LABELS_IN
           ) -> None:
    """Position `nrows` stacked axes inside the fixed margins, leaving `legend_rows` legend
    rows and `x_labels_in` inches of x labels below them."""
    width, height = fig.get_size_inches()
    bottom_in = x_labels_in + (legend_rows * LEGEND_ROW_IN + LEGEND_PAD_IN if legend_rows else 0)
    axes_in = (height - MARGIN_TOP_IN - bottom_in - (nrows - 1) * PANEL_GAP_IN) / nrows
    fig.subplots_adjust(left=MARGIN_LEFT_IN / width, right=1 - MARGIN_RIGHT_IN / width,
                        top=1 - MARGIN_TOP_IN / height, bottom=bottom_in / height,
                        hspace=PANEL_GAP_IN / axes_in)


def _style(i: int, v: VariantSeries) -> dict[str, Any]:
    colours = ["C0", "C1", "C2", "C3", "C4", "C5", "C6", "C8", "C9"]
    if not v.has_absorber:
        return {"color": "k", "linestyle": "--", "linewidth": 1.2}
    return {"color": colours[i % len(colours)], "linestyle": "-", "linewidth": 1.2}


def _finish(ax: Axes, ylabel: str | None, log_x: bool = True) -> None:
    if log_x:
        frequency_axis(ax, third_octaves="lines")
    if ylabel:
        ax.set_ylabel(ylabel)
    ax.grid(True, which="major", alpha=0.35)


def one_two_five(lo: float, hi: float) -> list[float]:
    """The 1-2-5 sequence (..., 0.1, 0.2, 0.5, 1, 2, 5, ...) from just below `lo` to just above
    `hi` (both > 0): the labelled ticks of a log axis."""
    first, last = int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi)))
    ticks = [m * 10.0**e for e in range(first, last + 1) for m in (1.0, 2.0, 5.0)]
    below = [t for t in ticks if t <= lo]
    above = [t for t in ticks if t >= hi]
    return [t for t in ticks if (below[-1] if below else lo) <= t <= (above[0] if above else hi)]


def _log_y(ax: Axes) -> None:
    """Log y axis labelled at a fixed 1-2-5 sequence over the data, when the axes hold positive
    values (a partial study may have none yet)."""
    values = [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()]
    positive = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in values] or [np.empty(0)])
    if positive.size:
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(FixedLocator(one_two_five(float(np.min(positive)),
                                                             float(np.max(positive)))))
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        ax.yaxis.set_minor_locator(FixedLocator([]))


def _legend(fig: Figure, axes: Sequence[Axes] | None = None,
            x_labels_in: float = X_LABELS_IN) -> None:
    """One legend for the whole figure, below the axes (never over the data); each label once.

    The axes are placed again (`_place`) to leave the legend's rows free below their x labels.
    """
    axes = list(axes if axes is not None else fig.axes)
    seen: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label and not label.startswith("_"):
                seen.setdefault(label, handle)
    rows = 0
    if seen:
        longest = max(len(label) for label in seen)
        ncols = max(1, min(len(seen), 3 if longest < 30 else 2 if longest < 48 else 1))
        rows = -(-len(seen) // ncols)
        fig.legend(list(seen.values()), list(seen), loc="lower center", ncols=ncols,
                   bbox_to_anchor=(0.5, LEGEND_PAD_IN / fig.get_size_inches()[1]),
                   fontsize="small", frameon=False, borderaxespad=0.0, borderpad=0.0,
                   labelspacing=0.4)
    _place(fig, len(axes), rows, x_labels_in)


def draw_receptance(fig: Figure, axes: list[Axes], variants: Sequence[VariantSeries],
                    title: str) -> None:
    """Point receptance: magnitude (log, m/N) and phase (degrees)."""
    mag, phase = axes
    for i, v in enumerate(variants):
        st = _style(i, v)
        mag.plot(v.frequency_hz, np.abs(v.point_receptance), label=v.label, **st)
        phase.plot(v.frequency_hz, np.degrees(np.angle(v.point_receptance)), **st)
    _log_y(mag)
    _finish(mag, "|point receptance|, m/N")
    _finish(phase, "phase, degrees")
    phase.set_ylim(-185, 5)
    phase.set_xlabel("frequency, Hz")
    fig.suptitle(title)
    _legend(fig)


def draw_transfer(fig: Figure, axes: list[Axes], variants: Sequence[VariantSeries],
                  title: str) -> None:
    """Transfer receptance magnitudes at each requested z (m)."""
    (ax,) = axes
    styles = ["-", "--", ":", "-."]
    drawn = False
    for i, v in enumerate(variants):
        colour = _style(i, v)["color"]
        for j, (z, rec) in enumerate(sorted(v.transfer_receptance.items())):
            ax.plot(v.frequency_hz, np.abs(rec), color=colour, linestyle=styles[j % len(styles)],
                    linewidth=1.1, label=f"{v.label}, z = {z:g} m")
            drawn = True
    if not drawn:
        raise QuantityUnavailable("no transfer receptance was requested (outputs.transfer_z)")
    _log_y(ax)
    _finish(ax, "|transfer receptance|, m/N")
    ax.set_xlabel("frequency, Hz")
    fig.suptitle(title)
    _legend(fig)


def draw_decay_rate(fig: Figure, axes: list[Axes], variants: Sequence[VariantSeries],
                    title: str) -> None:
    """Decay rate, both definitions (DR5 of the paper, EN 15461), unreliable points marked."""
    top, bottom = axes
    for ax, attr, name in ((top, "decay_rate_5span", "DR\u2085 (5 spans)"),
                           (bottom, "decay_rate_en15461", "EN 15461")):
        flagged = False
        for i, v in enumerate(variants):
            dr = getattr(v, attr)
            if dr is None:
                continue
            ax.plot(v.frequency_hz, dr, label=v.label, **_style(i, v))
            if v.decay_rate_unreliable is not None and v.decay_rate_unreliable.any():
                bad = v.decay_rate_unreliable
                ax.plot(v.frequency_hz[bad], dr[bad], "x", color=_style(i, v)["color"],
                        markersize=3, alpha=0.6,
                        label=None if flagged else "x: unreliable (receptance dip or DR < limit)")
                flagged = True
        _finish(ax, f"decay rate {name}, dB/m")
        ax.axhline(0.0, color="k", linewidth=0.6)
    if len(top.lines) + len(bottom.lines) <= 2:  # only the two zero lines
        raise QuantityUnavailable("the study has no decay-rate output")
    bottom.set_xlabel("frequency, Hz")
    fig.suptitle(title)
    _legend(fig)


def draw_decay_rate_bands(fig: Figure, axes: list[Axes], variants: Sequence[VariantSeries],
                          title: str) -> None:
    """EN 15461 decay rate averaged per one-third-octave band against the ISO 3095 limit curve."""
    (ax,) = axes
    iso_f, iso_dr = iso3095_curve()
    for i, v in enumerate(variants):
        if v.decay_rate_en15461 is None:
            continue
        centres = bands_in(v.frequency_hz)
        dr = band_means(v.frequency_hz, v.decay_rate_en15461, centres)
        ax.plot(centres, dr, marker="o", markersize=4, label=f"{v.label} (EN 15461, band mean)",
                **_style(i, v))
    if not ax.lines:
        raise QuantityUnavailable("the study has no EN 15461 decay-rate output")
    ax.step(iso_f, iso_dr, where="mid", color="r", linewidth=2.0,
            label="ISO 3095 reference-track minimum")
    _log_y(ax)
    _finish(ax, "decay rate, dB/m")
    ax.set_xlabel("one-third-octave band centre frequency, Hz")
    fig.suptitle(title)
    _legend(fig)


def _energy_label() -> str:
    return f"energy level, dB re {ENERGY_REFERENCE:g} {_ENERGY_UNIT}"


def draw_energy(fig: Figure, axes: list[Axes], variants: Sequence[VariantSeries],
                title: str) -> None:
    """Vibration energy levels of the rail, bottom bar and upper bar (dB re ENERGY_REFERENCE)."""
    for ax, key, name in zip(axes, ("rail", "bottom_bar", "upper_bar"),
                             ("rail", "bottom mass-bar", "upper mass-bar"), strict=True):
        for i, v in enumerate(variants):
            if key in v.energy and (key == "rail" or v.has_absorber):
                ax.plot(v.frequency_hz, energy_level_db(v.energy[key]), label=v.label,
                        **_style(i, v))
        _finish(ax, None)
        ax.set_title(f"{name}", fontsize="medium", loc="left")
    _finish_energy_figure(fig, axes, title, "the study has no energy output")


def _finish_energy_figure(fig: Figure, axes: list[Axes], title: str, missing: str) -> None:
    """Title, frequency axis and energy label of a stacked energy figure; refuse an empty one."""
    if not any(ax.lines for ax in axes):
        raise QuantityUnavailable(missing)
    fig.suptitle(title)
    axes[-1].set_xlabel("frequency, Hz")
    fig.supylabel(_energy_label(), fontsize="medium")
    _legend(fig, axes)


def draw_energy_bands(fig: Figure, axes: list[Axes], variants: Sequence[VariantSeries],
                      title: str) -> None:
    """One-third-octave band means of the rail's and the bars' energy, as levels."""
    rail_ax, bars_ax = axes
    for i, v in enumerate(variants):
        centres = bands_in(v.frequency_hz)
        st = _style(i, v)
        if "rail" in v.energy:
            rail_ax.plot(centres, energy_level_db(band_means(v.frequency_hz, v.energy["rail"],
                                                             centres)),
                         marker="o", markersize=4, label=v.label, **st)
        for key, marker, name in (("bottom_bar", "s", "bottom bar"),
                                  ("upper_bar", "^", "upper bar")):
            if v.has_absorber and key in v.energy:
                bars_ax.plot(centres, energy_level_db(band_means(v.frequency_hz, v.energy[key],
                                                                 centres)),
                             marker=marker, markersize=4, color=st["color"],
                             linestyle="-" if key == "bottom_bar" else ":",
                             label=f"{v.label}: {name}")
    if not rail_ax.lines:
        raise QuantityUnavailable("the study has no energy output")
    for ax, name in ((rail_ax, "rail"), (bars_ax, "mass-bars")):
        _finish(ax, None)
        ax.set_title(f"{name}, one-third-octave band means", fontsize="medium", loc="left")
    fig.suptitle(title)
    bars_ax.set_xlabel("one-third-octave band centre frequency, Hz")
    fig.supylabel(_energy_label(), fontsize="medium")
    _legend(fig)


def draw_rigid_bending(fig: Figure, axes: list[Axes], variants: Sequence[VariantSeries],
                       title: str) -> None:
    """Energy of each bar split into rigid-body (modes 1-2) and bending (modes >= 3) parts."""
    for ax, bar in zip(axes, ("bottom", "upper"), strict=True):
        for i, v in enumerate(variants):
            if not v.has_absorber:
                continue
            colour = _style(i, v)["color"]
            for part, ls in (("rigid", "-"), ("bending", ":")):
                key = f"{bar}_{part}"
                if key in v.split:
                    ax.plot(v.frequency_hz, energy_level_db(v.split[key]), color=colour,
                            linestyle=ls, linewidth=1.2, label=f"{v.label}: {part}")
        _finish(ax, None)
        ax.set_title(f"{bar} mass-bar: rigid body (solid) and bending (dotted)",
                     fontsize="medium", loc="left")
    _finish_energy_figure(fig, axes, title, "the study has no rigid/bending split (no absorber?)")


def draw_noise_reduction(fig: Figure, axes: list[Axes], variants: Sequence[VariantSeries],
                         title: str) -> None:
    """Estimated rail-noise reduction per one-third-octave band (grouped bars) and overall."""
    (ax,) = axes
    reductions = noise_reductions(variants)
    n = len(reductions)
    centres = reductions[0].band_centres_hz
    x = np.arange(len(centres))
    width = 0.8 / n
    for i, r in enumerate(reductions):
        ax.bar(x - 0.4 + (i + 0.5) * width, np.nan_to_num(r.per_band_db), width=width,
               color=f"C{i}", label=f"{r.label}: overall {r.overall_a_db:.1f} dB(A), "
                                   f"{r.overall_db:.1f} dB with bands weighted equally")
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set_xticks(x, [hz_label(c) for c in centres], rotation=60, fontsize="small")
    ax.set_xlabel("one-third-octave band centre frequency, Hz")
    ax.set_ylabel("reduction, dB (10 log\u2081\u2080 rail energy without / with)")
    ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title)
    _legend(fig, x_labels_in=X_LABELS_IN + 0.25)  # band labels rotated 60 degrees


_Drawer = Callable[[Figure, list[Axes], Sequence[VariantSeries], str], None]

#: Plot name -> (number of stacked axes, drawing function).
QUANTITIES: dict[str, tuple[int, _Drawer]] = {
    "receptance": (2, draw_receptance),
    "transfer_receptance": (1, draw_transfer),
    "decay_rate": (2, draw_decay_rate),
    "decay_rate_bands": (1, draw_decay_rate_bands),
    "energy": (3, draw_energy),
    "energy_bands": (2, draw_energy_bands),
    "rigid_bending": (2, draw_rigid_bending),
    "noise_reduction": (1, draw_noise_reduction),
}


def _study_name(results: Mapping[str, Any]) -> str:
    study = results.get("study") or {}
    name = study.get("name") if isinstance(study, Mapping) else None
    return str(name) if name else "study"


#: zlib level of the PNGs: 3 encodes in about half the time of PIL's default 6, files ~5% larger.
PNG_COMPRESS_LEVEL = 3


def figure_png(fig: Figure) -> bytes:
    """The figure as PNG bytes of PNG_SIZE pixels (RGB: the figures are opaque), at DPI."""
    from PIL import Image  # matplotlib's own dependency

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    canvas.draw()
    image = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba())
    buf = io.BytesIO()
    image.convert("RGB").save(buf, format="png", compress_level=PNG_COMPRESS_LEVEL,
                              dpi=(DPI, DPI))
    return buf.getvalue()


def plot_quantity(results: Mapping[str, Any], quantity: str) -> bytes:
    """One standard plot of a results document as PNG bytes (PNG_SIZE pixels).

    Raises UnknownQuantity (a KeyError) for a name not in QUANTITIES and QuantityUnavailable (a
    ValueError) when the study lacks the data for it.
    """
    if quantity not in QUANTITIES:
        raise UnknownQuantity(
            f"unknown plot {quantity!r}; choose one of {', '.join(QUANTITIES)}")
    variants = read_variants(results)
    if not any(np.isfinite(v.point_receptance).any() for v in variants):
        raise QuantityUnavailable("no frequency of the study has been computed yet")
    nrows, draw = QUANTITIES[quantity]
    fig, axes = _new_figure(nrows)
    draw(fig, axes, variants, f"{_study_name(results)}: {TITLES[quantity]}")
    return figure_png(fig)


def available_quantities(results: Mapping[str, Any]) -> list[str]:
    """The plot names this results document has data for."""
    variants = read_variants(results)
    out = []
    for name in QUANTITIES:
        if name == "noise_reduction":
            try:
                noise_reductions(variants)
            except QuantityUnavailable:
                continue
        elif name == "transfer_receptance" and not any(v.transfer_receptance for v in variants):
            continue
        elif name == "rigid_bending" and not any(v.split for v in variants if v.has_absorber):
            continue
        out.append(name)
    return out


def write_standard_plots(results: Mapping[str, Any], out_dir: Path, prefix: str = "",
                         quantities: Iterable[str] | None = None) -> list[Path]:
    """Write each available standard plot as `out_dir/<prefix><quantity>.png`; the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = list(quantities) if quantities is not None else available_quantities(results)
    paths = []
    for name in names:
        path = out_dir / f"{prefix}{name}.png"
        path.write_bytes(plot_quantity(results, name))
        paths.append(path)
    return paths
