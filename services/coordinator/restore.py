"""A study rebuilt from its archive on coordinator start: request, plan, accepted chunks, events."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from core.errors import UnavailableError
from schemas.status import StudyStatus
from schemas.study import StudyRequest
from schemas.sweep import content_hashes, frequency_arrays
from schemas.variant import Variant
from services.archive.marks import cancel_marked
from services.archive.reader import (
    ArchivedStudy,
    iter_chunks_in_time_order,
    read_archive,
    scan_archive_dir,
)
from services.archive.results import archived_variants
from services.archive.writer import ArchiveWriter
from services.coordinator.planning import (
    ChunkPlan,
    aligned_chunk_size,
    plan_chunks,
)
from services.coordinator.study import Study, chunk_event_stub, now_utc

log = logging.getLogger(__name__)


def _restore_chunk_size(archived: ArchivedStudy, variants: Sequence[Variant],
                        default: int) -> tuple[int, list[ChunkPlan]]:
    """The chunk size whose plan reproduces the archive's recorded chunk ids, and that plan."""
    recorded = archived.study.chunk_ids
    meta = archived.study.meta or {}
    candidates = [meta.get("chunk_size"), aligned_chunk_size(default), default]
    candidates += sorted({len(c.frequency_hz) for c in archived.chunks.values()}, reverse=True)
    ids = content_hashes(variants)
    freqs = frequency_arrays(variants)
    first: list[ChunkPlan] | None = None
    for size in candidates:
        if not isinstance(size, int) or size < 1:
            continue
        plan = plan_chunks(ids, freqs, size)
        if first is None:
            first = plan
        if recorded is None or [c.chunk_id for c in plan] == list(recorded):
            return size, plan
    assert first is not None
    return default, first


def study_from_archive(archived: ArchivedStudy, chunk_size: int) -> Study:
    """Rebuild a Study (request, variants, plan, accepted chunks, events) from its archive.

    The events get the ids they had when served live: "queued" (1), "running" (2, when a chunk
    or a summary's worker shows it was leased), a "chunk" and a "progress" event per archived
    chunk in archive order (the archived progress record's data when there is one), then the
    final status of a finished archive. A resumed study appends its new events after these.

    ValueError (e.g. pydantic's ValidationError) when the archived request or variants are no
    longer valid documents.
    """
    from schemas.base import ACCEPTED_MAX_WORK
    # a study accepted once is restored whatever today's max_work
    request = StudyRequest.model_validate(archived.request, context={"max_work": ACCEPTED_MAX_WORK})
    variants = archived_variants(archived, request)
    size, plan = _restore_chunk_size(archived, variants, chunk_size)
    meta = archived.study.meta or {}
    created = (datetime.fromisoformat(meta["created"]) if meta.get("created")
               else datetime.fromtimestamp(archived.start_ns / 1e9, UTC))
    study = Study(id=archived.study_id, request=request, variants=variants,
                  plan={c.chunk_id: c for c in plan},
                  name=meta.get("name", getattr(request, "name", None)),
                  tags=list(meta.get("tags") or getattr(request, "tags", None) or []),
                  created=created, idempotency_key=meta.get("idempotency_key"),
                  fingerprint=meta.get("fingerprint"))
    if request.optimize is not None or request.calibrate is not None:
        from services.coordinator import design as coordination

        coordination.restore(study, [t for _, t in archived.trials],
                             {cid: c.arrays for cid, c in archived.chunks.items()}, size)
    study.set_status("queued")
    chunks = [c for c in iter_chunks_in_time_order(archived)
              if c.chunk_id in study.plan]
    # a design study's trial events sit among its chunk events in archive order
    trials = sorted(archived.trials, key=lambda t: t[0])
    summary = archived.summary if archived.complete else None
    if chunks or (summary is not None and summary.workers):
        study.set_status("running")
    progress: dict[int, dict[str, Any]] = {}
    for record in archived.progress:
        if record.study_id == study.id:
            progress.setdefault(record.chunks_done, record.model_dump(
                mode="json", exclude={"schema_version"}))
    for chunk in chunks:
        while trials and trials[0][0] < chunk.log_time_ns:
            _restore_trial_event(study, trials.pop(0)[1])
        result = chunk.to_result(study.id)
        study.results[chunk.chunk_id] = dict(result.arrays)
        study.accepted.append(result)
        study.workers.add(chunk.worker_id)
        study.add_event("chunk", chunk_event_stub(chunk.chunk_id, study.chunks_done))
        study.add_event("progress", progress.get(study.chunks_done) or {
            "study_id": study.id, "chunks_done": study.chunks_done,
            "chunks_total": study.chunks_total, "elapsed_s": 0.0, "eta_seconds": None})
    for _, trial in trials:
        _restore_trial_event(study, trial)
    if summary is not None:
        study.workers.update(summary.workers)
        study.set_status(summary.status, summary.error)
    elif archived.complete:
        study.set_status("done" if not study.missing() else "failed",
                         None if not study.missing() else "archive finished without a summary")
    if archived.complete:
        study.release()
    study.updated = now_utc()
    study.archived_id = len(study.events)
    return study


def _restore_trial_event(study: Study, trial: dict[str, Any]) -> None:
    from services.coordinator import design as coordination
    from services.design.trials import TrialRecord

    study.add_event("trial", coordination.trial_event(study, TrialRecord.from_json(trial)))


def is_design_archive(archived: ArchivedStudy) -> bool:
    """Whether the archive holds a design study (optimize or calibrate)."""
    return (archived.request.get("optimize") is not None
            or archived.request.get("calibrate") is not None)


def archived_design_results(archived: ArchivedStudy) -> dict[str, Any] | None:
    """The results document of an archived design study (as the coordinator serves it), or None
    for any other study. Rebuilt by replaying its /trial records; nothing is computed. The
    archive must have been read with its arrays."""
    from services.coordinator import design as coordination

    if not is_design_archive(archived):
        return None
    size = (archived.study.meta or {}).get("chunk_size")
    study = study_from_archive(archived, size if isinstance(size, int) and size > 0 else 1)
    return coordination.results(study, {cid: c.arrays for cid, c in archived.chunks.items()})


def ended_before(archived: ArchivedStudy, archive_dir: Path) -> tuple[str, str | None] | None:
    """(status, error) of an unfinished archive's study that had ended: a cancel mark, or a
    /summary record that survived a cut through the file's end; None if it had not ended."""
    if cancel_marked(archive_dir, archived.study_id):
        return "cancelled", None
    summary = archived.summary
    if summary is not None and summary.study_id == archived.study_id:
        return summary.status, summary.error
    return None


class StudyNotRestored(UnavailableError, LookupError):
    """The study's archive is in the archive directory but could not be restored (the reason is
    its status' error); its file is left as it is, for a later restart or a person."""

    def __init__(self, study_id: str, reason: str) -> None:
        super().__init__(study_id, reason)
        self.study_id, self.reason = study_id, reason

    def __str__(self) -> str:
        return (f"study {self.study_id} is listed from its archive but could not be restored "
                f"({self.reason}); fix the cause and restart the server")


def unrestored_status(study_id: str, path: Path, reason: str,
                      meta: dict[str, Any] | None) -> StudyStatus:
    """The status of a study whose archive could not be restored: failed, with the reason."""
    meta = meta or {}
    try:
        when = datetime.fromtimestamp(path.stat().st_mtime, UTC)
    except OSError:
        when = datetime.now(UTC)
    try:
        created = datetime.fromisoformat(meta["created"]) if meta.get("created") else when
    except (TypeError, ValueError):
        created = when
    name = meta.get("name")
    tags = meta.get("tags")
    return StudyStatus(
        id=study_id, name=name if isinstance(name, str) else None,
        tags=[t for t in tags if isinstance(t, str)] if isinstance(tags, list) else [],
        status="failed", chunks_done=0, chunks_total=0, created=created, updated=when,
        error=f"not restored from its archive {path.name}: {reason}")


def restored_study(archived: ArchivedStudy, archive_dir: Path,
                   chunk_size: int) -> tuple[Study, ArchivedStudy]:
    """One archived study rebuilt, with its archive (reading and rewriting files, outside any
    lock): a finished one without its arrays (read back when asked for; a finished design
    study with them, its trials' loop is rebuilt from them), an unfinished one with its archive
    resumed for writing. Whatever stops it is raised (ArchiveError, OSError, an invalid
    document's ValueError, a design loop that cannot be rebuilt)."""
    if archived.complete and is_design_archive(archived):
        archived = read_archive(archived.path)
    study = study_from_archive(archived, chunk_size)
    if not study.final:
        study.archive = ArchiveWriter.resume(archive_dir, study.id)
    return study, archived


def restore_each(archive_dir: Path, chunk_size: int, lock: AbstractContextManager[Any],
                 register: Callable[[Study, ArchivedStudy], None],
                 unrestored: Callable[[str, Path, str, dict[str, Any] | None], None]) -> None:
    """Every archive of `archive_dir` restored on its own: rebuilt outside `lock`, then
    `register`ed under it. One that cannot be (unreadable, a document no longer valid here, a
    design loop that cannot be rebuilt, a registration that raised) is logged and passed to
    `unrestored` (study id, path, reason, the archive's meta), its file left as it is, and the
    others are restored whatever it raised."""
    skipped: list[tuple[Path, str]] = []
    for archived in scan_archive_dir(archive_dir, finished_arrays=False, skipped=skipped):
        study: Study | None = None
        try:
            study, archived = restored_study(archived, archive_dir, chunk_size)
            with lock:
                register(study, archived)
        except Exception as exc:  # noqa: BLE001 - one archive must not stop the others
            log.exception("archive %s not restored: %s", archived.path, exc)
            if study is not None and study.archive is not None:
                study.archive.close()
            unrestored(archived.study_id, archived.path, f"{type(exc).__name__}: {exc}",
                       archived.study.meta)
    for path, reason in skipped:
        unrestored(path.name[: -len(path.suffix)], path, reason, None)


def resumed_end(study: Study, archived: ArchivedStudy,
                archive_dir: Path) -> tuple[str, str | None] | None:
    """The (status, error) an unfinished restored study is ended with at once: its archive was
    cut after the study ended, or every chunk was archived before it was finished; None when
    its missing chunks are to be computed."""
    ended = ended_before(archived, archive_dir)
    if ended is not None:
        log.warning("study %s: archive cut after it ended %s; finished again as %s",
                    study.id, ended[0], ended[0])
        return ended
    if not study.missing():
        log.info("study %s: every chunk was archived; finished as done", study.id)
        return "done", None
    return None
