"""Flattened ticks draw what matplotlib's ticks draw; the PNG encoder writes what it is given."""

from __future__ import annotations

import io
import json
import struct
import zlib
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.image import imread
from PIL import Image

from services.results.axes import new_figure, render
from services.results.plots import QUANTITIES, draw_figure
from services.results.png import encode_png
from services.results.series import QuantityUnavailable, read_variants
from services.results.ticks import flatten_ticks, tick_labels
from tests.services.test_plots import results_for

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@cache
def _variants_of(example: str) -> Any:
    return read_variants(results_for(json.loads((EXAMPLES / f"{example}.json").read_text())))


@pytest.fixture(scope="module")
def small_variants() -> Any:
    return _variants_of("small")


def _pixels(fig: Figure) -> np.ndarray:
    return render(fig).copy()


@pytest.mark.parametrize("example", ["small", "fig3"])  # fig3: a length sweep, with transfer
@pytest.mark.parametrize("quantity", list(QUANTITIES))
def test_flattened_ticks_draw_exactly_the_pixels_of_matplotlibs_ticks(example: str,
                                                                      quantity: str) -> None:
    variants = _variants_of(example)
    nrows, draw = QUANTITIES[quantity]
    fig, axes = new_figure(nrows)
    try:
        draw(fig, axes, variants, quantity)
    except QuantityUnavailable:
        pytest.skip(f"{example} has no {quantity}")
    reference = _pixels(fig)  # matplotlib's Tick objects: marks, labels, grid, axis labels
    flattened = _pixels(draw_figure(variants, quantity, quantity))
    assert reference.shape == flattened.shape
    differing = np.any(reference != flattened, axis=2)
    assert not differing.any(), f"{differing.sum()} pixels differ, e.g. at (row, col) " \
                                f"{np.argwhere(differing)[:5].tolist()}"


def test_a_flattened_figure_asks_matplotlib_for_no_tick_objects(small_variants: Any) -> None:
    fig = draw_figure(small_variants, "energy", "energy")
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            assert len(axis.get_majorticklocs()) == 0 and len(axis.get_minorticklocs()) == 0
    assert [t.get_text() for t in tick_labels(fig.axes[0], "y")]  # the labels are Texts instead


def test_flattening_twice_adds_nothing(small_variants: Any) -> None:
    fig = draw_figure(small_variants, "receptance", "receptance")
    before = [len(ax.get_children()) for ax in fig.axes]
    flatten_ticks(fig)
    assert [len(ax.get_children()) for ax in fig.axes] == before


def _plain_figure() -> tuple[Figure, Any]:
    fig = Figure(figsize=(4, 3), dpi=100)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def test_an_offset_or_common_exponent_is_folded_into_each_label() -> None:
    for values in ([1e6 + 1, 1e6 + 3], [2e-9, 7e-9]):  # matplotlib: "+1e6" / "1e-9" aside
        fig, ax = _plain_figure()
        ax.plot([0, 1], values)
        flatten_ticks(fig)
        labels = tick_labels(ax, "y")
        assert len(labels) >= 3
        for t in labels:  # each label alone names its value
            assert float(t.get_text().replace("\u2212", "-")) == pytest.approx(
                t.get_position()[1], rel=1e-9)


def test_labels_only_within_the_view_and_minor_ticks_not_on_major_ones() -> None:
    fig, ax = _plain_figure()
    ax.plot([1.5, 7.5], [0.0, 1.0])
    ax.set_xticks([0, 2, 4, 6, 8])
    ax.set_xticks([2, 3, 5, 7, 9], minor=True)
    ax.set_xlim(1.5, 7.5)  # after set_xticks, which widens the view to its ticks
    flatten_ticks(fig)
    assert [t.get_text() for t in tick_labels(ax, "x")] == ["2", "4", "6"]
    minor_marks = [line for line in ax.lines if line.get_markersize() == 2.0]  # rc minor size
    (marks,) = minor_marks
    assert list(marks.get_xdata()) == [3, 5, 7]


def test_png_holds_exactly_the_pixels_and_the_resolution() -> None:
    rng = np.random.default_rng(7)
    rgba = rng.integers(0, 256, size=(31, 47, 4), dtype=np.uint8)
    for image in (rgba, np.ascontiguousarray(rgba[:, :, :3])):
        data = encode_png(image, 100)
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        at, kinds = 8, []
        while at < len(data):  # every chunk's CRC (PIL's decoder does not check IDAT's)
            (size,) = struct.unpack(">I", data[at:at + 4])
            kind, body = data[at + 4:at + 8], data[at + 8:at + 8 + size]
            (crc,) = struct.unpack(">I", data[at + 8 + size:at + 12 + size])
            assert crc == zlib.crc32(kind + body) & 0xFFFFFFFF, kind
            kinds.append(kind)
            at += 12 + size
        assert kinds == [b"IHDR", b"pHYs", b"IDAT", b"IEND"]
        decoded = Image.open(io.BytesIO(data))
        assert decoded.mode == "RGB" and decoded.size == (47, 31)
        assert decoded.info["dpi"] == pytest.approx((100, 100), abs=0.01)
        np.testing.assert_array_equal(np.asarray(decoded), rgba[:, :, :3])
        np.testing.assert_array_equal(
            np.rint(imread(io.BytesIO(data), format="png") * 255).astype(np.uint8),
            rgba[:, :, :3])


def test_png_refuses_what_is_not_an_8_bit_rgb_image() -> None:
    with pytest.raises(ValueError, match="uint8"):
        encode_png(np.zeros((4, 4, 3), dtype=float), 100)
    with pytest.raises(ValueError, match="shape"):
        encode_png(np.zeros((4, 4), dtype=np.uint8), 100)
    with pytest.raises(ValueError, match="at least one pixel"):
        encode_png(np.zeros((0, 4, 3), dtype=np.uint8), 100)
    with pytest.raises(ValueError, match="dpi must be positive"):
        encode_png(np.zeros((4, 4, 3), dtype=np.uint8), 0)


def test_ticks_and_grid_are_drawn_where_matplotlib_draws_the_axis() -> None:
    def drawn(flatten: bool) -> np.ndarray:
        fig, (ax,) = new_figure(1)
        ax.bar([1, 2, 3], [3, 1, 2], width=0.9, color="k")
        ax.grid(True, color="r", linewidth=3)
        ax.set_axisbelow(True)  # the grid under the bars
        if flatten:
            flatten_ticks(fig)
        return _pixels(fig)

    np.testing.assert_array_equal(drawn(True), drawn(False))


def test_limits_changed_after_flattening_are_refused_not_drawn_wrong() -> None:
    fig, (ax,) = new_figure(1)
    ax.plot([1, 2, 3], [1, 4, 9])
    flatten_ticks(fig)
    ax.plot([1, 2, 3], [100, 200, 300])  # autoscale is off: the ticks stay true
    _pixels(fig)
    ax.set_ylim(0, 50)
    with pytest.raises(RuntimeError, match="limits changed after flatten_ticks"):
        _pixels(fig)


def test_minor_tick_labels_are_refused_not_dropped() -> None:
    fig, (ax,) = new_figure(1)
    ax.plot([200, 300, 400], [1, 2, 3])
    ax.set_xscale("log")  # under a decade: matplotlib labels minor ticks
    with pytest.raises(ValueError, match="minor tick labels"):
        flatten_ticks(fig)


def test_plots_drawn_in_parallel_threads_leave_the_global_rcparams_as_they_were(
        small_variants: Any) -> None:
    import threading

    import matplotlib as mpl

    from services.results.axes import figure_png

    before = dict(mpl.rcParams)
    errors: list[BaseException] = []

    def draw() -> None:
        try:
            for quantity in ("receptance", "energy", "noise_reduction"):
                figure_png(draw_figure(small_variants, quantity, quantity))
        except BaseException as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=draw) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors
    assert dict(mpl.rcParams) == before  # plot_style's values not left behind


@pytest.mark.parametrize("shift", [0.0, 5.0])  # as computed (a band < 0); every band > 0
def test_noise_reduction_bars_scale_the_axis_as_matplotlibs_bars_would(
        shift: float, monkeypatch: pytest.MonkeyPatch) -> None:
    from services.results import plots
    from services.results.analysis import noise_reductions

    variants = _variants_of("small")
    reductions = noise_reductions(variants)
    for r in reductions:
        r.per_band_db[:] += shift
    monkeypatch.setattr(plots, "noise_reductions", lambda _: reductions)
    fig = draw_figure(variants, "noise_reduction", "noise reduction")
    ref, (ax,) = new_figure(1)
    n = len(reductions)
    x = np.arange(len(reductions[0].band_centres_hz))
    for i, r in enumerate(reductions):
        ax.bar(x - 0.4 + i * 0.8 / n, np.nan_to_num(r.per_band_db), width=0.8 / n,
               align="edge")
    ax.axhline(0.0)
    assert fig.axes[0].get_ylim() == pytest.approx(ax.get_ylim())
