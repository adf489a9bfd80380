"""Axis ticks drawn as a few plain artists instead of matplotlib's Tick objects.

matplotlib draws every tick location as a Tick (two marker lines, a grid line and two texts),
created, styled and laid out again for each axes at each draw: in the standard plots that was
most of the drawing time. `flatten_ticks` replaces an axes' ticks, once its data and limits are
final, by the same marks drawn more cheaply: one marker line per axis for the major ticks and
one for the minor ones, one LineCollection of grid lines, and one Text per label, placed as
matplotlib places them (same sizes, pads, fonts and alignments); each axis label is then fixed
just outside its tick labels, where matplotlib's own layout puts it.

What is drawn still comes from matplotlib's ordinary calls (the locators, the formatters,
`Axis.set_tick_params`, `Axes.grid`, `Axes.tick_params`), so a plot is written as usual and
flattened last. Supported is what the standard plots use: ticks and labels on the bottom and
left sides (matplotlib's defaults), any tick direction, numeric label rotation, labels and grid
lines at the major ticks only (minor ticks are marks).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast
from weakref import WeakKeyDictionary

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.axis import Axis, XAxis
from matplotlib.backend_bases import RendererBase
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.markers import TICKDOWN, TICKLEFT, TICKRIGHT, TICKUP
from matplotlib.text import Text
from matplotlib.ticker import NullLocator, ScalarFormatter
from matplotlib.transforms import TransformedPatchPath

#: The gid of the tick label Texts flatten_ticks adds, per axis ("x" or "y").
LABEL_GID = {"x": "tick-label-x", "y": "tick-label-y"}

#: Flattened axes -> their (x, y) view limits then: ticks drawn for other limits would lie.
_FLATTENED: WeakKeyDictionary[Axes, tuple[tuple[float, ...], tuple[float, ...]]] = (
    WeakKeyDictionary())

#: Tick marker per (axis, direction): the marker of matplotlib's tick1line.
_MARKERS: dict[tuple[str, str], Any] = {
    ("x", "out"): TICKDOWN, ("x", "in"): TICKUP, ("x", "inout"): "|",
    ("y", "out"): TICKLEFT, ("y", "in"): TICKRIGHT, ("y", "inout"): "_"}


@dataclass
class _Plan:
    """What one axis draws: tick locations, major labels, and its tick parameters."""

    axes: Axes
    axis: Axis
    name: str  # "x" or "y"
    major: list[float]
    labels: list[str]
    minor: list[float]
    major_params: dict[str, Any]
    minor_params: dict[str, Any]


def _in_view(axis: Axis, locs: Any) -> np.ndarray:
    """A boolean mask of the locations within the axis' view (matplotlib's tolerance: a tick
    exactly at a limit is drawn)."""
    locs = np.asarray(locs, dtype=float)
    if locs.size == 0:
        return np.zeros(0, dtype=bool)
    transform = axis.get_transform()
    lo, hi = sorted(transform.transform(np.asarray(axis.get_view_interval(), dtype=float)))
    with np.errstate(invalid="ignore", divide="ignore"):
        t = transform.transform(locs)
    tol = 1e-10 * max(hi - lo, 1e-300)
    return np.isfinite(t) & (t >= lo - tol) & (t <= hi + tol)


def _major_labels(axis: Axis, locs: list[float]) -> list[str]:
    """The major formatter's labels of `locs`, self-contained: a ScalarFormatter's offset or
    common exponent (which matplotlib shows in a separate text) is folded into each label."""
    formatter = axis.get_major_formatter()
    labels = list(formatter.format_ticks(locs))
    if isinstance(formatter, ScalarFormatter) and formatter.get_offset():
        labels = [f"{v + 0.0:.12g}".replace("-", "\u2212") for v in locs]
    return labels


def _plan(ax: Axes, axis: Axis, name: str) -> _Plan:
    major_all = [float(v) for v in axis.get_major_locator()()]
    labels_all = _major_labels(axis, major_all)
    keep = _in_view(axis, major_all)
    major = [v for v, k in zip(major_all, keep, strict=True) if k]
    labels = [s for s, k in zip(labels_all, keep, strict=True) if k]
    minor_all = [float(v) for v in axis.get_minor_locator()()]
    minor_keep = _in_view(axis, minor_all)
    shown = [v for v, k in zip(minor_all, minor_keep, strict=True) if k]
    if any(axis.get_minor_formatter().format_ticks(shown)):
        raise ValueError(f"flatten_ticks draws no minor tick labels, and the {name} axis' minor "
                         "formatter gives some: set a NullFormatter or label major ticks")
    # a minor tick on a major one is not drawn twice (matplotlib's remove_overlapping_locs)
    minor = [v for v, k in zip(minor_all, minor_keep, strict=True)
             if k and not np.isclose(major, v, rtol=1e-10, atol=0).any()]
    return _Plan(ax, axis, name, major, labels, minor, axis.get_tick_params("major"),
                 axis.get_tick_params("minor"))


def _rc(key: str) -> Any:
    """An rcParams value by a computed name (the stubs type only literal names)."""
    return cast(dict[str, Any], mpl.rcParams)[key]


def _tick_rc(name: str, which: str, key: str) -> Any:
    return _rc(f"{name}tick.{which}.{key}")


def _tick_marks(plan: _Plan, locs: list[float], which: str) -> Line2D | None:
    params = plan.major_params if which == "major" else plan.minor_params
    side = "bottom" if plan.name == "x" else "left"
    if not locs or not params.get(side, True):
        return None
    direction = params.get("direction", _rc(f"{plan.name}tick.direction"))
    colour = params.get("color", _rc(f"{plan.name}tick.color"))
    ones = [0.0] * len(locs)
    xy = (locs, ones) if plan.name == "x" else (ones, locs)
    transform = (plan.axes.get_xaxis_transform("tick1") if plan.name == "x"
                 else plan.axes.get_yaxis_transform("tick1"))
    return Line2D(*xy, linestyle="none", marker=_MARKERS[plan.name, direction],
                  markersize=params.get("length", _tick_rc(plan.name, which, "size")),
                  markeredgewidth=params.get("width", _tick_rc(plan.name, which, "width")),
                  color=colour, markeredgecolor=colour, transform=transform, clip_on=False,
                  zorder=plan.axis.get_zorder())


def _grid(plan: _Plan) -> LineCollection | None:
    params = plan.major_params
    if not plan.major or not params.get("gridOn", False):
        return None
    if plan.name == "x":
        segments = [[(v, 0.0), (v, 1.0)] for v in plan.major]
        transform = plan.axes.get_xaxis_transform("grid")
    else:
        segments = [[(0.0, v), (1.0, v)] for v in plan.major]
        transform = plan.axes.get_yaxis_transform("grid")
    return LineCollection(
        segments, colors=params.get("grid_color", _rc("grid.color")),
        linewidths=params.get("grid_linewidth", _rc("grid.linewidth")),
        linestyles=params.get("grid_linestyle", _rc("grid.linestyle")),
        alpha=params.get("grid_alpha", _rc("grid.alpha")), transform=transform,
        zorder=plan.axis.get_zorder())  # where matplotlib draws the axis (set_axisbelow)


def _tick_labels(plan: _Plan) -> list[Text]:
    params = plan.major_params
    name = plan.name
    if not plan.major or not params.get("labelbottom" if name == "x" else "labelleft", True):
        return []
    direction = params.get("direction", _rc(f"{name}tick.direction"))
    length = params.get("length", _tick_rc(name, "major", "size"))
    outside = {"out": length, "in": 0.0, "inout": length / 2}[direction]
    pad = params.get("pad", _tick_rc(name, "major", "pad")) + outside
    transform, va, ha = (plan.axes.get_xaxis_text1_transform(pad) if name == "x"
                         else plan.axes.get_yaxis_text1_transform(pad))
    colour = params.get("labelcolor", _rc(f"{name}tick.labelcolor"))
    if colour == "inherit":
        colour = params.get("color", _rc(f"{name}tick.color"))
    rotation = params.get("rotation", 0)
    style: dict[str, Any] = {"fontsize": params.get("labelsize", _rc(f"{name}tick.labelsize")),
             "color": colour, "rotation": rotation if isinstance(rotation, int | float) else 0,
             "rotation_mode": params.get("rotation_mode"), "va": va, "ha": ha,
             "transform": transform, "clip_on": False, "gid": LABEL_GID[name],
             "zorder": plan.axis.get_zorder()}
    return [Text(v, 0.0, s, **style) if name == "x" else Text(0.0, v, s, **style)
            for v, s in zip(plan.major, plan.labels, strict=True) if s]


def _place_axis_label(plan: _Plan, labels: list[Text], renderer: RendererBase, dpi: float
                      ) -> None:
    """Fix the axis label just outside its tick labels, labelpad away (matplotlib's place)."""
    ax, axis = plan.axes, plan.axis
    if not axis.label.get_text():
        return
    pad_px = axis.labelpad * dpi / 72
    box = ax.bbox
    if isinstance(axis, XAxis):
        edge = min([t.get_window_extent(renderer).y0 for t in labels], default=box.y0)
        axis.set_label_coords(0.5, (edge - pad_px - box.y0) / box.height)
    else:
        edge = min([t.get_window_extent(renderer).x0 for t in labels], default=box.x0)
        axis.set_label_coords((edge - pad_px - box.x0) / box.width, 0.5)


def flatten_ticks(fig: Figure) -> None:
    """Replace the ticks of every axes of `fig` by plain artists drawing the same (see the
    module's docstring). Call it when the data, limits, scales and axes positions are final;
    calling it again does nothing for axes already flattened."""
    axes = [ax for ax in fig.axes if ax not in _FLATTENED]
    # every plan before any locator changes: axes sharing x share their locators
    plans = [_plan(ax, axis, name) for ax in axes
             for axis, name in ((ax.xaxis, "x"), (ax.yaxis, "y"))]
    for plan in plans:
        plan.axis.set_major_locator(NullLocator())
        plan.axis.set_minor_locator(NullLocator())
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]  # the Agg canvas
    patch_paths = {ax: TransformedPatchPath(ax.patch) for ax in axes}
    for plan in plans:
        grid = _grid(plan)
        if grid is not None:
            plan.axes.add_collection(grid, autolim=False)
        marks = [_tick_marks(plan, locs, which)
                 for locs, which in ((plan.major, "major"), (plan.minor, "minor"))]
        labels = _tick_labels(plan)
        for artist in [*(m for m in marks if m is not None), *labels]:
            # the axes' clip path given once (add_artist would make one per artist); unused,
            # as these are drawn outside the axes unclipped
            artist.set_clip_path(patch_paths[plan.axes])
            plan.axes.add_artist(artist)
        _place_axis_label(plan, labels, renderer, fig.dpi)
    for ax in axes:
        ax.set_autoscale_on(False)  # more data later must not move the limits under the ticks
        _FLATTENED[ax] = (tuple(ax.get_xlim()), tuple(ax.get_ylim()))


def check_flattened(fig: Figure) -> None:
    """RuntimeError if a flattened axes of `fig` has other view limits than when its ticks
    were flattened (they would mark the wrong values)."""
    for ax in fig.axes:
        then = _FLATTENED.get(ax)
        if then is not None and then != (tuple(ax.get_xlim()), tuple(ax.get_ylim())):
            raise RuntimeError("an axes' limits changed after flatten_ticks: set limits before "
                               "flattening its ticks")


def tick_labels(ax: Axes, name: str) -> list[Text]:
    """The tick label Texts flatten_ticks gave the x (`name="x"`) or y axis of `ax`."""
    return [t for t in ax.texts if t.get_gid() == LABEL_GID[name]]
