"""Replay of an archived study: describe it, rebuild its results document, plot it, re-publish it.

`main(args)` is what `railsweep replay FILE.mcap [--plot DIR] [--json] [--publish [--speed N]]`
runs. Re-published chunk results go on the same zenoh result keys workers use, as the same
`ChunkResult` frames, so a live consumer cannot tell a replay from a run.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from schemas.keys import Keys
from services.archive.reader import ArchivedChunk, ArchivedStudy, iter_chunks_in_time_order

log = logging.getLogger(__name__)


def _iso(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).isoformat(timespec="seconds")


def describe(study: ArchivedStudy) -> str:
    """A few human-readable lines: the study, what the archive holds, and its summary."""
    name = study.request.get("name") if isinstance(study.request, dict) else None
    planned = study.study.chunk_ids
    state = "finished" if study.complete else "unfinished (resumable)"
    chunks = f"{len(study.chunks)}/{len(planned)}" if planned is not None else \
        f"{len(study.chunks)}"
    lines = [f"study {study.study_id}" + (f" ({name})" if name else ""),
             f"  archive: {study.path} ({state})",
             f"  format: railsweep archive {study.format_version} "
             f"({'protobuf' if study.format_version >= 2 else 'JSON'} chunk records)",
             f"  variants: {study.variant_count}"
             + (" (a sweep's, by content hash)" if study.study.variant_hashes is not None else "")
             + f", chunks archived: {chunks}"]
    times = [c.log_time_ns for c in study.chunks.values()]
    if times:
        span = (max(times) - study.start_ns) / 1e9
        lines.append(f"  started {_iso(study.start_ns)}, last chunk after {span:.3f} s")
    if study.progress:
        last = study.progress[-1]
        lines.append(f"  last progress: {last.chunks_done}/{last.chunks_total} chunks")
    s = study.summary
    if s is None:
        lines.append("  summary: none (the study did not finish)")
    else:
        lines.append(f"  summary: {s.status}, {s.chunks_done}/{s.chunks_total} chunks, "
                     f"elapsed {s.elapsed_s:.3f} s, workers: {', '.join(s.workers) or '-'}"
                     + (f", error: {s.error}" if s.error else ""))
    return "\n".join(lines)


# --------------------------------------------------------------------------- publishing


@dataclass(frozen=True)
class Scheduled:
    """One chunk to re-publish `delay_s` seconds after the replay starts."""

    delay_s: float
    chunk: ArchivedChunk


def schedule(study: ArchivedStudy, speed: float | None = 1.0) -> list[Scheduled]:
    """The chunks in archive order with their publish delays, s.

    Delays keep the original spacing of the chunks' log times divided by `speed` (2 = twice as
    fast); `speed=None` or inf publishes back to back. ValueError for speed <= 0.
    """
    if speed is not None and not speed > 0:
        raise ValueError(f"speed must be a positive factor (2 = twice as fast), got {speed!r}")
    chunks = list(iter_chunks_in_time_order(study))
    if not chunks:
        return []
    t0 = chunks[0].log_time_ns
    if speed is None or speed == float("inf"):
        return [Scheduled(0.0, c) for c in chunks]
    return [Scheduled((c.log_time_ns - t0) / 1e9 / float(speed), c) for c in chunks]


def publish(study: ArchivedStudy, session: Any, keys: Keys, speed: float | None = 1.0, *,
            stop: threading.Event | None = None,
            clock: Callable[[], float] = time.monotonic) -> int:
    """Re-publish every archived chunk result on its result key at the scheduled pace.

    Returns how many were published (fewer if `stop` was set). Blocks; call it from a thread
    you own when the caller must stay responsive.
    """
    from services.bus.sessions import put  # zenoh is only needed when publishing

    stop = stop or threading.Event()
    start = clock()
    sent = 0
    for item in schedule(study, speed):
        wait = start + item.delay_s - clock()
        if wait > 0 and stop.wait(wait):
            break
        if stop.is_set():
            break
        put(session, keys.result(study.study_id, item.chunk.chunk_id),
            item.chunk.to_result(study.study_id).to_bytes())
        sent += 1
        log.info("replay %s: published chunk %s (%d/%d)", study.study_id, item.chunk.chunk_id,
                 sent, len(study.chunks))
    return sent
