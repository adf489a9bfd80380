"""The CLI's progress bar: counts, percentage and a linear ETA on the stream it is given."""

from __future__ import annotations

import io

import pytest

from services.cli.terminal import ProgressBar, format_seconds


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize(("seconds", "text"), [(0, "0:00"), (59.6, "1:00"), (125, "2:05"),
                                               (3725, "1:02:05"), (float("nan"), "--:--"),
                                               (-1, "--:--")])
def test_format_seconds(seconds: float, text: str) -> None:
    assert format_seconds(seconds) == text


def test_eta_is_linear_in_chunks_done() -> None:
    clock = FakeClock()
    stream = io.StringIO()
    bar = ProgressBar(10, label="s", stream=stream, clock=clock)
    clock.t += 30.0
    bar.update(3)
    assert bar.eta_seconds() == pytest.approx(70.0)
    line = stream.getvalue().split("\r")[-1]
    assert "3/10 chunks" in line and " 30.0%" in line and "ETA 1:10" in line
    assert "elapsed 0:30" in line


def test_eta_unknown_before_first_chunk_and_zero_at_end() -> None:
    clock = FakeClock()
    stream = io.StringIO()
    with ProgressBar(4, stream=stream, clock=clock) as bar:
        bar.update(0)
        assert "ETA --:--" in stream.getvalue()
        clock.t += 8
        bar.update(4)
    text = stream.getvalue()
    assert text.endswith("\n")
    assert text.split("\r")[-1].rstrip().endswith("4/4 chunks 100.0% elapsed 0:08 ETA 0:00")


def test_total_can_grow_and_done_is_clamped() -> None:
    stream = io.StringIO()
    bar = ProgressBar(2, stream=stream, clock=FakeClock())
    bar.update(5)
    assert bar.done == 2
    bar.update(3, total=6)
    assert "3/6 chunks" in stream.getvalue().split("\r")[-1]
