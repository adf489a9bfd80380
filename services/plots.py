"""Standard plots of a results document (matplotlib, Agg, no pyplot state): PNG bytes or files.

Every plot overlays the variants of the study, each named in the legend by what makes it differ
from the others (e.g. ``absorber.length=0.6``), so a parametric study reads at a glance.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from core.metrics import (
    ENERGY_REFERENCE,
    ISO3095_LIMIT,
    band_average,
    noise_reduction_db,
    third_octave_centres,
)

FIGSIZE_IN = (9.0, 6.0)
DPI = 100
#: Pixel size (width, height) of every PNG written here.
PNG_SIZE = (int(FIGSIZE_IN[0] * DPI), int(FIGSIZE_IN[1] * DPI))

BARE_LABEL = "no absorber"
_ENERGY_UNIT = "m\u00b3 s\u207b\u00b2 N\u207b\u00b2"


class UnknownQuantity(KeyError):
    """The plot name is not one of QUANTITIES."""


class QuantityUnavailable(ValueError):
    """The study has no data for this plot (e.g. noise reduction without a bare-track variant)."""


# --------------------------------------------------------------------------- reading the document


@dataclass(frozen=True)
class VariantSeries:
    """One variant of a results document as numpy arrays (SI units, frequency axis first)."""

    label: str
    has_absorber: bool
    frequency_hz: np.ndarray
    point_receptance: np.ndarray  # complex, m/N
    transfer_receptance: dict[float, np.ndarray] = field(default_factory=dict)  # z (m) -> complex
    decay_rate_5span: np.ndarray | None = None  # dB/m
    decay_rate_en15461: np.ndarray | None = None  # dB/m
    decay_rate_unreliable: np.ndarray | None = None  # bool
    energy: dict[str, np.ndarray] = field(default_factory=dict)  # rail, bottom_bar, upper_bar
    split: dict[str, np.ndarray] = field(default_factory=dict)  # bottom_rigid, ..., upper_bending


def _complex(value: Mapping[str, Any]) -> np.ndarray:
    """{"re": [...], "im": [...]} (null for unknown) as a complex array (nan where unknown)."""
    return _floats(value["re"]) + 1j * _floats(value["im"])


def _floats(value: Sequence[Any]) -> np.ndarray:
    """A series with nulls (unknown values) as a float array with nan."""
    return np.asarray([math.nan if v is None else v for v in value], dtype=float)


def _optional(value: Sequence[Any] | None) -> np.ndarray | None:
    return None if value is None else _floats(value)


def _flatten(doc: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(doc, Mapping):
        out: dict[str, Any] = {}
        for key, val in doc.items():
            out.update(_flatten(val, f"{prefix}{key}."))
        if not doc and prefix:
            out[prefix[:-1]] = {}
        return out
    return {prefix[:-1]: doc}


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _variant_parameters(variant: Mapping[str, Any]) -> Mapping[str, Any]:
    params = variant.get("parameters")
    return params if isinstance(params, Mapping) else {}


def _override_labels(variants: Sequence[Mapping[str, Any]]) -> list[list[str]] | None:
    """Per variant, the overridden parameters whose values differ between variants."""
    flats = []
    for v in variants:
        ov = v.get("overrides")
        if not isinstance(ov, Mapping):
            return None
        flat: dict[str, Any] = {}
        for path, value in ov.items():
            if isinstance(value, Mapping):
                flat.update(_flatten(value, f"{path}."))
            else:
                flat[str(path)] = value
        flats.append(flat)
    keys = sorted(set().union(*flats)) if flats else []
    out = []
    for flat in flats:
        parts = []
        if "absorber" in flat and flat["absorber"] is None:
            parts.append(BARE_LABEL)
        for key in keys:
            if key == "absorber" or key not in flat:
                continue
            # a bare variant has no absorber.* values to differ from
            others = [f for f in flats if not (key.startswith("absorber.") and
                                               "absorber" in f and f["absorber"] is None)]
            if len(flats) == 1 or any(f.get(key, _MISSING) != flat[key] for f in others):
                parts.append(f"{key}={_fmt(flat[key])}")
        out.append(parts)
    return out if all(out) else None


_MISSING = object()


def variant_labels(variants: Sequence[Mapping[str, Any]]) -> list[str]:
    """A legend label per variant: its own label, else its overrides that differ, else the
    resolved parameters that differ between variants.

    A variant without absorber is called "no absorber"; parameters under ``absorber.`` are then
    not compared against it.
    """
    from_overrides = _override_labels(variants)
    params = [_variant_parameters(v) for v in variants]
    bare = ["absorber" in p and p.get("absorber") is None for p in params]
    flats = [_flatten({k: v for k, v in p.items() if k not in ("name", "label")}) for p in params]
    keys = sorted(set().union(*flats)) if flats else []
    labels = []
    for i, variant in enumerate(variants):
        own = variant.get("label")
        if isinstance(own, str) and own:
            labels.append(own)
            continue
        if from_overrides is not None:
            labels.append(", ".join(from_overrides[i]))
            continue
        differing = []
        for key in keys:
            if bare[i] and key.startswith("absorber"):
                continue
            others = [f.get(key) for j, f in enumerate(flats) if j != i and not
                      (bare[j] and key.startswith("absorber"))]
            if any(o != flats[i].get(key) for o in others) and key in flats[i]:
                differing.append(f"{key}={_fmt(flats[i][key])}")
        parts = ([BARE_LABEL] if bare[i] else []) + differing
        labels.append(", ".join(parts) if parts else
                      (BARE_LABEL if bare[i] else f"variant {i + 1}"))
    if len(set(labels)) < len(labels):
        labels = [f"{lab} (#{i + 1})" for i, lab in enumerate(labels)]
    return labels


def read_variants(results: Mapping[str, Any]) -> list[VariantSeries]:
    """The variants of a results document (schemas.results.ResultsDocument) as VariantSeries."""
    variants = results.get("variants") or []
    if not variants:
        raise QuantityUnavailable("the results document has no variants (is the study finished?)")
    labels = variant_labels(variants)
    out = []
    for label, v in zip(labels, variants, strict=True):
        energy_doc = v.get("energy") or {}
        energy = {k: _floats(energy_doc[k]) for k in ("rail", "bottom_bar", "upper_bar")
                  if energy_doc.get(k) is not None}
        split = {f"{bar}_{part}": _floats(series[part])
                 for bar in ("bottom", "upper")
                 if (series := (v.get("rigid_bending") or {}).get(f"{bar}_bar")) is not None
                 for part in ("rigid", "bending")}
        unreliable = v.get("decay_rate_unreliable")
        out.append(VariantSeries(
            label=label,
            has_absorber=_variant_parameters(v).get("absorber") is not None,
            frequency_hz=np.asarray(v["frequency_hz"], dtype=float),
            point_receptance=_complex(v["point_receptance"]),
            transfer_receptance={float(t["z"]): _complex(t)
                                 for t in v.get("transfer_receptance") or ()},
            decay_rate_5span=_optional(v.get("decay_rate_5span_db_per_m")),
            decay_rate_en15461=_optional(v.get("decay_rate_en15461_db_per_m")),
            decay_rate_unreliable=(None if unreliable is None
                                   else np.array([bool(x) for x in unreliable])),
            energy=energy,
            split=split,
        ))
    return out


# --------------------------------------------------------------------------- derived numbers


def energy_level_db(energy: np.ndarray) -> np.ndarray:
    """10 log10(E / ENERGY_REFERENCE), dB; zero energy gives -inf, masked as nan."""
    e = np.asarray(energy, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 10.0 * np.log10(e / ENERGY_REFERENCE)
    return np.where(np.isfinite(out), out, np.nan)


def bands_in(frequency_hz: np.ndarray) -> np.ndarray:
    """Nominal one-third-octave band centres (Hz) within the range of the frequencies."""
    f = np.asarray(frequency_hz, dtype=float)
    centres = np.asarray(third_octave_centres(float(f.min()), float(f.max())), dtype=float)
    return centres


def band_means(frequency_hz: np.ndarray, values: np.ndarray,
               centres: np.ndarray) -> np.ndarray:
    """Mean of `values` over each one-third-octave band (nan where a band has no samples)."""
    return np.asarray(band_average(np.asarray(frequency_hz), np.asarray(values), centres),
                      dtype=float)


@dataclass(frozen=True)
class NoiseReduction:
    """Estimated drop of rail-radiated noise (dB) of a treated variant against the bare track.

    Rail radiation is taken proportional to the rail's vibration energy (physics.md section 4), so
    the reduction per band is 10 log10(E_bare / E_treated) of the band-mean rail energies, and the
    overall figure the same over the sum of the band means (every band weighted equally, as
    for a pink force spectrum; no A-weighting).
    """

    label: str
    band_centres_hz: np.ndarray
    per_band_db: np.ndarray
    overall_db: float


def noise_reductions(variants: Sequence[VariantSeries]) -> list[NoiseReduction]:
    """Reduction for each absorber variant against the study's bare-track variant.

    Raises QuantityUnavailable if the study has no bare variant, no treated one, or their
    frequency grids differ.
    """
    bare = [v for v in variants if not v.has_absorber]
    treated = [v for v in variants if v.has_absorber]
    if not bare or not treated:
        raise QuantityUnavailable(
            "noise reduction needs a variant without absorber (\"absorber\": null) and one with")
    ref = bare[0]
    if "rail" not in ref.energy:
        raise QuantityUnavailable("noise reduction needs the rail energy output")
    centres = bands_in(ref.frequency_hz)
    e_ref = band_means(ref.frequency_hz, ref.energy["rail"], centres)
    out = []
    for v in treated:
        if v.frequency_hz.shape != ref.frequency_hz.shape or not np.allclose(
                v.frequency_hz, ref.frequency_hz, rtol=1e-12, atol=0):
            raise QuantityUnavailable(
                f"variant {v.label!r} and {ref.label!r} use different frequencies")
        e = band_means(v.frequency_hz, v.energy["rail"], centres)
        ok = np.isfinite(e) & np.isfinite(e_ref) & (e > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            per_band = np.where(ok, noise_reduction_db(e_ref, e), np.nan)
        overall = (float(noise_reduction_db(np.sum(e_ref[ok]), np.sum(e[ok]))) if ok.any()
                   else math.nan)
        out.append(NoiseReduction(v.label, centres, per_band, overall))
    return out


def iso3095_curve() -> tuple[np.ndarray, np.ndarray]:
    """ISO 3095 reference-track minimum decay rate: (band centres Hz, dB/m)."""
    if isinstance(ISO3095_LIMIT, Mapping):
        items = sorted((float(k), float(v)) for k, v in ISO3095_LIMIT.items())
        return np.array([k for k, _ in items]), np.array([v for _, v in items])
    arr = np.asarray(ISO3095_LIMIT, dtype=float)
    return arr[0], arr[1]


# --------------------------------------------------------------------------- drawing


def _new_figure(nrows: int = 1) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _style(i: int, v: VariantSeries) -> dict[str, Any]:
    colours = ["C0", "C1", "C2", "C3", "C4", "C5", "C6", "C8", "C9"]
    if not v.has_absorber:
        return {"color": "k", "linestyle": "--", "linewidth": 1.2}
    return {"color": colours[i % len(colours)], "linestyle": "-", "linewidth": 1.2}


def _finish(ax: Axes, ylabel: str, log_x: bool = True) -> None:
    if log_x:
        ax.set_xscale("log")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)


def _log_y(ax: Axes) -> None:
    """Log y axis when the axes hold positive values (a partial study may have none yet)."""
    values = [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()]
    if any(np.any(np.isfinite(v) & (v > 0)) for v in values):
        ax.set_yscale("log")


def _legend(ax: Axes) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small")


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
    mag.set_title(title)
    _legend(mag)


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
    ax.set_title(title)
    _legend(ax)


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
    top.set_title(title)
    _legend(top)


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
    ax.set_title(title)
    _legend(ax)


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
        _finish(ax, "dB")
        ax.set_title(f"{name}", fontsize="medium", loc="left")
        _legend(ax)
    _finish_energy_figure(fig, axes, title, "the study has no energy output")


def _finish_energy_figure(fig: Figure, axes: list[Axes], title: str, missing: str) -> None:
    """Title, frequency axis and energy label of a stacked energy figure; refuse an empty one."""
    if not any(ax.lines for ax in axes):
        raise QuantityUnavailable(missing)
    fig.suptitle(title)
    axes[-1].set_xlabel("frequency, Hz")
    fig.supylabel(_energy_label(), fontsize="medium")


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
        _finish(ax, "dB")
        ax.set_title(f"{name}, one-third-octave band means", fontsize="medium", loc="left")
        _legend(ax)
    fig.suptitle(title)
    bars_ax.set_xlabel("one-third-octave band centre frequency, Hz")
    fig.supylabel(_energy_label(), fontsize="medium")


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
        _finish(ax, "dB")
        ax.set_title(f"{bar} mass-bar: rigid body (solid) and bending (dotted)",
                     fontsize="medium", loc="left")
        _legend(ax)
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
               color=f"C{i}", label=f"{r.label}: overall {r.overall_db:.1f} dB "
                                   "(bands weighted equally)")
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set_xticks(x, [f"{c:g}" for c in centres], rotation=60, fontsize="small")
    ax.set_xlabel("one-third-octave band centre frequency, Hz")
    ax.set_ylabel("rail-noise reduction, dB (rail energy without / with absorber)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(title)
    _legend(ax)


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


def figure_png(fig: Figure) -> bytes:
    """The figure as PNG bytes of PNG_SIZE pixels."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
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
    draw(fig, axes, variants, f"{_study_name(results)}: {quantity.replace('_', ' ')}")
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
