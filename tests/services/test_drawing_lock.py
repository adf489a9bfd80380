"""Every figure is drawn holding the process's drawing lock (services.drawing), so no plot is
drawn with the settings another thread's standard plot holds (text hinting)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from services.design import plots as design_plots
from services.drawing import exclusive_drawing
from services.paper import figures as paper_figures
from services.results.axes import figure_png


def _figure() -> Figure:
    fig = Figure(figsize=(2, 2), dpi=50)
    FigureCanvasAgg(fig)
    fig.subplots().plot([1, 2], [3, 4])
    return fig


@pytest.mark.parametrize("draw", [
    pytest.param(lambda fig, tmp: design_plots._png(fig), id="design plot"),
    pytest.param(lambda fig, tmp: paper_figures._save(fig, tmp / "p.png"), id="paper figure"),
    pytest.param(lambda fig, tmp: figure_png(fig), id="standard plot"),
])
def test_drawing_waits_for_the_lock(draw: Callable[[Figure, Path], object],
                                    tmp_path: Path) -> None:
    fig = _figure()
    done = threading.Event()

    def run() -> None:
        draw(fig, tmp_path)
        done.set()

    with exclusive_drawing():  # another thread drawing a standard plot
        thread = threading.Thread(target=run, daemon=True)
        thread.start()
        assert not done.wait(0.5)  # blocked on the lock, not drawn meanwhile
    assert done.wait(30)
    thread.join(5)
