"""Replay of an archived study: describe it, rebuild its results document, plot it, re-publish it.

`main(args)` is what `railsweep replay FILE.mcap [--plot DIR] [--json] [--publish [--speed N]]`
runs. Re-published chunk results go on the same zenoh result keys workers use, as the same
`ChunkResult` frames, so a live consumer cannot tell a replay from a run.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from schemas.keys import Keys
from services.archive import ArchivedChunk, ArchivedStudy, ArchiveError, read_archive

log = logging.getLogger(__name__)

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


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
             f"  variants: {len(study.variants)}, chunks archived: {chunks}"]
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
    chunks = sorted(study.chunks.values(), key=lambda c: c.log_time_ns)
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
    from services.bus import put  # zenoh is only needed when publishing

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


# --------------------------------------------------------------------------- results


def results_document(source: ArchivedStudy | str | Path) -> dict[str, Any]:
    """The results document of an archived study, built as the API builds it live.

    Same builder (schemas.results.build_results_document), same request, variants and chunk
    arrays (bitwise as received), so a finished study's document equals the one served live.
    An unfinished archive gives a partial document with status null.
    """
    from schemas.results import build_results_document
    from schemas.study import StudyRequest
    from schemas.variant import Variant

    study = source if isinstance(source, ArchivedStudy) else read_archive(source)
    # the archive's work was accepted by the server that ran it: do not re-apply a local cap
    request = StudyRequest.model_validate(study.request, context={"max_work": sys.maxsize})
    variants = [Variant.model_validate(v) for v in study.variants]
    arrays: dict[int | str, list[dict[str, Any]]] = {}
    for chunk in sorted(study.chunks.values(), key=lambda c: c.log_time_ns):
        arrays.setdefault(chunk.variant_id, []).append(chunk.arrays)
    status = study.summary.status if study.summary is not None else None
    return build_results_document(request, arrays, study_id=study.study_id, status=status,
                                  variants=variants)


# --------------------------------------------------------------------------- command


def _out(text: str, stream: TextIO | None = None) -> None:
    stream = stream or sys.stdout
    stream.write(text + "\n")
    stream.flush()


def _publish_from_args(study: ArchivedStudy, args: argparse.Namespace) -> int:
    from services.bus import open_session
    from services.settings import Settings

    overrides = {k: getattr(args, k) for k in ("listen", "connect", "namespace")
                 if getattr(args, k, None) is not None}
    settings = Settings(**overrides)
    # a replay is a client of the running service's router (or of the routers named)
    endpoints = settings.connect or settings.listen
    speed = 1.0 if getattr(args, "speed", None) is None else float(args.speed)
    with open_session("client", connect=endpoints, base=settings.zenoh_config) as session:
        return publish(study, session, Keys(settings.namespace), speed)


def main(args: argparse.Namespace) -> int:
    """Run `railsweep replay` with parsed arguments (see services.cli); an exit code."""
    path = Path(args.archive_file)
    speed = getattr(args, "speed", None)
    if getattr(args, "publish", False) and speed is not None and not speed > 0:
        _out(f"error: --speed must be a positive factor (2 = twice as fast, inf = back to back), "
             f"got {speed!r}", sys.stderr)
        return EXIT_USAGE
    try:
        study = read_archive(path)
    except FileNotFoundError:
        _out(f"error: no such archive: {path}", sys.stderr)
        return EXIT_USAGE
    except ArchiveError as exc:
        _out(f"error: {exc}", sys.stderr)
        return EXIT_USAGE
    want_json = bool(getattr(args, "json", False))
    # with --json, stdout holds only the document
    _out(describe(study), sys.stderr if want_json else sys.stdout)
    if want_json or getattr(args, "plot", None):
        doc = results_document(study)
        if want_json:
            _out(json.dumps(doc, separators=(",", ":"), allow_nan=False))
        if getattr(args, "plot", None):
            from services.cli import safe_name
            from services.plots import write_standard_plots

            # the archive's study_id is unchecked input: never let it name a path outside DIR
            prefix = safe_name(study.study_id, path.stem)
            paths = write_standard_plots(doc, Path(args.plot), prefix=f"{prefix}-")
            _out(f"plots: {', '.join(str(p) for p in paths)}",
                 sys.stderr if want_json else sys.stdout)
    if getattr(args, "publish", False):
        sent = _publish_from_args(study, args)
        _out(f"published {sent} chunk results", sys.stderr if want_json else sys.stdout)
    return EXIT_OK


def replay_main(argv: Sequence[str] | None = None) -> int:
    """`python -m services.replay FILE.mcap ...`: the same as `railsweep replay`."""
    p = argparse.ArgumentParser(prog="railsweep replay")
    p.add_argument("archive_file", type=Path, metavar="FILE.mcap")
    p.add_argument("--plot", type=Path, metavar="DIR")
    p.add_argument("--json", action="store_true")
    p.add_argument("--publish", action="store_true")
    p.add_argument("--speed", type=float, default=None)
    p.add_argument("--listen")
    p.add_argument("--connect")
    p.add_argument("--namespace")
    return main(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(replay_main())
