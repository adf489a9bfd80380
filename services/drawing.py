"""The process's one lock for drawing matplotlib figures.

matplotlib keeps its settings (rcParams) process-wide, and the standard plots change one of
them (text hinting) while they draw (services.results.axes.plot_style). The API draws plots in
a thread pool, so every figure is drawn holding this lock: none is drawn with another plot's
settings, and none leaves them behind.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

_LOCK = threading.RLock()


@contextmanager
def exclusive_drawing() -> Iterator[None]:
    """Hold while measuring or drawing a figure (reentrant)."""
    with _LOCK:
        yield
