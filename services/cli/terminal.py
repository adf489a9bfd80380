"""Terminal output of the `railsweep` command: its lines and tables on stdout, a progress bar."""

from __future__ import annotations

import io
import sys
import time
from collections.abc import Sequence
from typing import TextIO


def format_seconds(seconds: float) -> str:
    """`seconds` as m:ss (or h:mm:ss from one hour on); '--:--' when unknown."""
    if seconds != seconds or seconds < 0 or seconds == float("inf"):  # nan, negative or unbounded
        return "--:--"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressBar:
    """Chunks done out of total, redrawn in place with carriage returns.

    ETA is linear in the chunks done since the bar started: elapsed * (total - done) / done.
    """

    def __init__(self, total: int, label: str = "", stream: TextIO | None = None,
                 width: int = 30, clock=time.monotonic) -> None:
        self.total = max(int(total), 0)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._clock = clock
        self._start = clock()
        self.done = 0
        self._last_line = ""

    def eta_seconds(self) -> float:
        """Estimated seconds until done (nan before the first chunk)."""
        if self.done <= 0:
            return float("nan")
        elapsed = self._clock() - self._start
        return elapsed * (self.total - self.done) / self.done

    def render(self) -> str:
        """The bar as one line of text (no newline)."""
        frac = self.done / self.total if self.total else 1.0
        filled = int(round(frac * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        elapsed = format_seconds(self._clock() - self._start)
        eta = format_seconds(self.eta_seconds()) if self.done < self.total else "0:00"
        prefix = f"{self.label} " if self.label else ""
        return (f"{prefix}[{bar}] {self.done}/{self.total} chunks {100 * frac:5.1f}% "
                f"elapsed {elapsed} ETA {eta}")

    def update(self, done: int, total: int | None = None) -> None:
        """Set the chunks done (and optionally the total) and redraw."""
        if total is not None:
            self.total = max(int(total), 0)
        self.done = min(max(int(done), 0), self.total) if self.total else int(done)
        line = self.render()
        if line != self._last_line:
            pad = " " * max(len(self._last_line) - len(line), 0)
            self.stream.write("\r" + line + pad)
            self.stream.flush()
            self._last_line = line

    def close(self) -> None:
        """Finish the line."""
        if self._last_line:
            self.stream.write("\n")
            self.stream.flush()
            self._last_line = ""

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def say(text: str) -> None:
    """User-facing output of the command (stdout)."""
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def table(headers: Sequence[str], rows: Sequence[Sequence[object]], *, title: str | None = None,
          stream: TextIO | None = None) -> None:
    """A table on stdout (rich: boxed on a terminal, plain columns that never wrap otherwise)."""
    from rich import box
    from rich.console import Console
    from rich.table import Table

    out = stream if stream is not None else sys.stdout
    terminal = out.isatty()
    grid = Table(*headers, title=title, box=box.SIMPLE_HEAVY if terminal else box.SIMPLE,
                 title_justify="left", header_style="bold" if terminal else "")
    for row in rows:
        grid.add_row(*("" if cell is None else str(cell) for cell in row))
    if terminal:
        Console(file=out, highlight=False, emoji=False).print(grid)
    else:  # plain text for pipes and logs: no escapes, no wrapping, no trailing blanks
        buffer = io.StringIO()
        Console(file=buffer, width=250, no_color=True, color_system=None, highlight=False,
                emoji=False).print(grid)
        out.write("".join(line.rstrip() + "\n" for line in buffer.getvalue().splitlines()))
    out.flush()
