"""Run a study end to end on a started coordinator: submit, follow, write its outputs.

Used by `railsweep run` and `railsweep paper`. Progress goes to an optional sink made by the caller
(the CLI passes its terminal bar), so this module holds no terminal code.
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from services.ids import safe_name

log = logging.getLogger(__name__)


class StudyRejected(ValueError):
    """The coordinator refused the study (e.g. more work than max_work)."""


class StudyFailed(RuntimeError):
    """The study ended failed or cancelled."""


class ProgressSink(Protocol):
    """What follows a run's progress: `update(chunks_done, chunks_total)`, then `close()`."""

    def update(self, done: int, total: int | None = None) -> None: ...

    def close(self) -> None: ...


#: Makes the sink of one study: `factory(chunks_total, label=name)` (e.g. cli's ProgressBar).
ProgressFactory = Callable[..., ProgressSink]


@dataclass(frozen=True)
class RunOutputs:
    """Where `railsweep run` put a study's outputs."""

    study_id: str
    name: str
    results: Path
    archive: Path
    plots: list[Path]


def wait_for_study(coord: Any, study_id: str, bar: ProgressSink | None = None,
                   poll_seconds: float = 5.0) -> Any:
    """Block until the study is final, following its events; the final StudyStatus."""
    after = 0
    status = coord.get(study_id)
    while not status.final:
        for event in coord.events(study_id, after=after, timeout=poll_seconds):
            after = max(after, event.id)
        status = coord.get(study_id)
        if bar is not None:
            bar.update(status.chunks_done, status.chunks_total)
    if bar is not None:
        bar.update(status.chunks_done, status.chunks_total)
    return status


def run_on(coord: Any, request: Any, out_dir: Path, *, plots: bool = True,
           progress: ProgressFactory | None = None, fallback_name: str = "study") -> RunOutputs:
    """Submit `request` to a started coordinator, wait, and write results, archive and plots.

    StudyRejected if the coordinator refuses it, StudyFailed unless it ends done.
    """
    from services.design.plots import write_design_plots
    from services.results.plots import write_standard_plots

    name = safe_name(getattr(request, "name", None), fallback_name)
    out_dir.mkdir(parents=True, exist_ok=True)
    from services.coordinator.engine import StudyLimitExceeded

    try:
        status = coord.submit(request)
    except StudyLimitExceeded as exc:
        raise StudyRejected(f"study {name}: {exc}") from exc
    log.info("study %s (%s) submitted: %d chunks", status.id, name, status.chunks_total)
    bar = progress(status.chunks_total, label=name) if progress is not None else None
    try:
        status = wait_for_study(coord, status.id, bar)
    finally:
        if bar is not None:
            bar.close()
    if status.status != "done":
        raise StudyFailed(f"study {name} ({status.id}) {status.status}"
                            + (f": {status.error}" if status.error else ""))
    doc = coord.results(status.id)
    results_path = out_dir / f"{name}.json"
    results_path.write_text(json.dumps(doc), encoding="utf-8")
    archive_path = out_dir / f"{name}.mcap"
    shutil.copyfile(coord.archive_path(status.id), archive_path)
    plot_paths = write_standard_plots(doc, out_dir, prefix=f"{name}-") if plots else []
    if plots and "optimization" in doc:
        plot_paths += write_design_plots(doc, out_dir, prefix=f"{name}-")
    return RunOutputs(status.id, name, results_path, archive_path, plot_paths)


def run_study(request: Any, settings: Any, out_dir: Path, **kwargs: Any) -> RunOutputs:
    """Compute one study through the embedded router, coordinator and local workers."""
    from services.local import EmbeddedService

    with EmbeddedService(settings) as coord:
        return run_on(coord, request, out_dir, **kwargs)
