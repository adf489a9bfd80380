"""The coordinator's API side: submit, get, list, cancel, results, events, workers, waits, stats.

`Registry` holds the state every study lives in and answers the API's calls under the shared lock;
`engine.Coordinator` extends it with the bus threads that change that state. Domain errors here
are mapped to HTTP problems in services.api.problems. Over 400 lines on purpose: every call the
API makes (with the waits for a background restore and the shared encoded events they need) reads
one state under one lock, and is read best in one place.
"""

from __future__ import annotations

import builtins
import logging
import os
import queue as queue_mod
import threading
import time
import uuid
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from schemas import json_numbers
from schemas.keys import Keys
from schemas.messages import ChunkResult
from schemas.status import StudyEvent, StudyStatus, WorkerInfo
from schemas.sweep import content_hash_at, content_hashes, frequency_arrays
from schemas.variant import json_sha256
from services.archive.lock import DirectoryLock
from services.archive.marks import write_cancel_mark
from services.archive.reader import (
    archive_path,
)
from services.archive.writer import ArchiveWriter
from services.coordinator import design as coordination
from services.coordinator.errors import (
    ArchiveUnavailable,
    CoordinatorNotRunning,
    IdempotencyConflict,
    StudyLimitExceeded,
    StudyNotFound,
)
from services.coordinator.held import ArchiveCache, HeldArrays
from services.coordinator.held_queries import HeldQueries
from services.coordinator.planning import aligned_chunk_size, plan_chunks
from services.coordinator.restore import StudyNotRestored, unrestored_status
from services.coordinator.results_view import ResultsView
from services.coordinator.roster import Roster
from services.coordinator.study import (
    Study,
    hydrate_events,
    variant_arrays,
)
from services.coordinator.work_queue import WorkQueue
from services.settings import Settings

log = logging.getLogger(__name__)

STAT_NAMES = ("tasks_sent", "results_accepted", "results_duplicate", "results_late",
              "results_foreign", "results_malformed", "results_mismatched", "results_unleased",
              "queries_malformed", "chunk_failures", "requeued_lost", "requeued_expired")


ARCHIVE_CACHE = 4  # finished studies whose arrays are kept after reading them from the archive
#: chunk arrays of studies in flight kept in memory, all studies together (bytes); older ones are
#: dropped once on disk and read back from the archive when asked for
HELD_ARRAY_BYTES = 64 * 1024 * 1024
ENCODED_CACHE_BYTES = 64 * 1024 * 1024  # JSON texts of served events kept for every stream
RESTORE_WAIT_S = 20.0  # a call for a study not read yet waits this long for the archive dir (s)
ARCHIVE_PROBLEM_S = 30.0  # an archive failure keeps /readyz "not ready" this long (s)


class Registry(ResultsView):
    """Studies, idempotency keys, known workers and the work queue, changed under one lock."""

    def __init__(self, settings: Settings, *, background_restore: bool = False) -> None:
        """`background_restore`: the engine reads the archive directory after start() returns
        (a server answers at once; unknown studies wait, then 503, until it is read)."""
        self.settings = settings
        self.background_restore = background_restore
        self._restoring = False
        self.keys = Keys(settings.namespace)
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._queue = WorkQueue(settings.lease_seconds)
        self._studies: dict[str, Study] = {}
        # archives found but not restorable: listed as failed studies with the reason
        self._unrestored: dict[str, StudyStatus] = {}
        self._idempotency: dict[str, str] = {}
        self._roster = Roster()  # the workers seen, alive or lost
        self._archives = ArchiveCache(settings.archive, ARCHIVE_CACHE)
        self._held_arrays = HeldArrays()  # chunk arrays of studies in flight, oldest first
        self._encoded: OrderedDict[tuple[str, int], str] = OrderedDict()
        self._encoded_bytes = 0
        self._encode_lock = threading.Lock()
        self._dir_lock: DirectoryLock | None = None
        self._archive_problem: str | None = None  # the last archive failure, until a success
        self._archive_problem_at = 0.0  # monotonic s of that failure
        self._held = HeldQueries(self.keys.work)  # the engine's held work queries
        self._inbox: queue_mod.Queue[tuple[str, Any] | None] = queue_mod.Queue()
        self._running = False
        self._stats: dict[str, int] = dict.fromkeys(STAT_NAMES, 0)

    def submit(self, request: Any, idempotency_key: str | None = None) -> StudyStatus:
        """Plan and queue a study; the same idempotency key and document return the same study."""
        self._require_running()
        if self._restoring:
            with self._lock:
                self._await_restore()
            if self._restoring:
                raise ArchiveUnavailable(
                    "the archive directory is still being read (its studies and idempotency "
                    "keys are not all known yet); retry shortly")
        fingerprint = json_sha256(request.model_dump(mode="json"))
        with self._lock:
            if idempotency_key is not None and idempotency_key in self._idempotency:
                existing = self._studies[self._idempotency[idempotency_key]]
                if existing.fingerprint != fingerprint:
                    raise IdempotencyConflict(
                        "this Idempotency-Key was used for a different study document; use a "
                        "new key for a new study")
                return existing.snapshot()
        design = coordination.is_design(request)
        variants = [] if design else request.resolve()
        work = coordination.work(request) if design else request.work
        # callers validate with context={"max_work": settings.max_work} (the API does); this
        # guards those that did not, with the same one cap
        if work > self.settings.max_work:
            raise StudyLimitExceeded(
                f"the study asks for {work} solved frequencies over {len(variants)} variants, "
                f"more than max_work = {self.settings.max_work}; split it or coarsen the "
                "frequency grid")
        study_id = uuid.uuid4().hex
        chunk_size = aligned_chunk_size(self.settings.chunk_size)
        plan = plan_chunks(content_hashes(variants), frequency_arrays(variants), chunk_size)
        study = Study(id=study_id, request=request, variants=variants,
                      plan={c.chunk_id: c for c in plan}, name=getattr(request, "name", None),
                      tags=list(getattr(request, "tags", None) or []),
                      idempotency_key=idempotency_key, fingerprint=fingerprint)
        if design:  # the loop's first variants; the rest are planned as trials come back
            plan = coordination.start(study, chunk_size)
            variants = study.variants
        meta = {"name": study.name, "tags": study.tags, "created": study.created.isoformat(),
                "idempotency_key": idempotency_key, "fingerprint": fingerprint,
                "chunk_size": chunk_size}
        try:
            writer = ArchiveWriter.create(
                self.settings.archive, study_id, request, variants, [c.chunk_id for c in plan],
                meta=meta)
        except OSError as exc:
            self._archive_problem = (f"cannot create the study's archive in "
                                     f"{self.settings.archive}: {exc.strerror or exc}")
            self._archive_problem_at = time.monotonic()
            raise ArchiveUnavailable(
                f"{self._archive_problem}; make the directory writable with free space "
                "(RAILSWEEP_ARCHIVE)") from exc
        self._archive_problem = None
        with self._lock:
            if idempotency_key is not None and idempotency_key in self._idempotency:
                writer.close()
                archive_path(self.settings.archive, study_id).unlink(missing_ok=True)
                return self.submit(request, idempotency_key)
            study.archive = writer
            self._studies[study_id] = study
            if idempotency_key is not None:
                self._idempotency[idempotency_key] = study_id
            study.set_status("queued")
            self._queue.add(study_id, study.plan)
            if design:
                self._design_records(study, coordination.pending_records(study))
                if not study.plan and coordination.done(study):  # every design was invalid
                    self._end_study(study, "done", None)
            self._changed.notify_all()
            snapshot = study.snapshot()
        self._inbox.put(("wake", None))
        log.info("study %s (%s) queued: %d variants, %d solved frequencies, %d chunks", study_id,
                 study.name, len(variants), work, len(plan))
        return snapshot

    def get(self, study_id: str) -> StudyStatus:
        with self._lock:
            if study_id in self._unrestored and study_id not in self._studies:
                return self._unrestored[study_id]
            return self._study(study_id).snapshot()

    def list(self, status: str | None = None, tag: str | None = None, offset: int = 0,
             limit: int = 50) -> tuple[list[StudyStatus], int]:
        """Studies in submission order, filtered by status and tag; (page, total matching)."""
        with self._lock:
            every: builtins.list[Study | StudyStatus] = [*self._studies.values()]
            every += sorted((u for i, u in self._unrestored.items() if i not in self._studies),
                            key=lambda u: (u.created, u.id))  # listed after the restored ones
            matching = [s for s in every
                        if (status is None or s.status == status)
                        and (tag is None or tag in s.tags)]
            page = matching[max(offset, 0):max(offset, 0) + max(limit, 0)]
            return [s if isinstance(s, StudyStatus) else s.snapshot() for s in page], \
                len(matching)

    def cancel(self, study_id: str) -> StudyStatus:
        """Cancel a queued or running study (a final one is returned unchanged).

        The cancel is on disk before this returns: a sidecar ``<id>.cancelled`` (written and
        fsynced) that a restart reads even if the archive was cut after it; then the archive is
        finished as cancelled. ArchiveUnavailable (nothing changed) if the sidecar cannot be
        written.
        """
        with self._lock:
            study = self._study(study_id)
            if not study.final:
                try:
                    write_cancel_mark(self.settings.archive, study_id)
                except OSError as exc:
                    raise ArchiveUnavailable(
                        f"cannot record the cancel of study {study_id} in "
                        f"{self.settings.archive}: {exc.strerror or exc}") from exc
                self._end_study(study, "cancelled", None)
            return study.snapshot()

    def events(self, study_id: str, after: int = 0,
               timeout: float = 15.0) -> builtins.list[StudyEvent]:
        """Events with id > `after`; blocks until one exists, the study is final, or `timeout`."""
        events = self.events_light(study_id, after, timeout)
        if any(e.kind == "chunk" and e.data.get("released") for e in events):
            events = hydrate_events(self._studies[study_id], events,
                                    self._event_arrays(study_id, events))
        return events

    def _event_arrays(self, study_id: str, events: builtins.list[StudyEvent]
                      ) -> dict[str, dict[str, np.ndarray]]:
        """Chunk id -> arrays of the chunk events among `events`: from the study's results
        while it holds them, else from its finished archive."""
        wanted = [e.data["chunk_id"] for e in events if e.kind == "chunk"]
        with self._lock:
            study = self._study(study_id)
            if not study.released:
                held = {cid: arrays for cid in wanted
                        if (arrays := study.results.get(cid)) is not None}
                if len(held) == len(wanted):
                    return held
        if not study.released:  # a stream that fell behind: its chunks are read back from disk
            return self._live_arrays(study_id)
        return self._archived_arrays(study_id, wanted)

    def _hold_arrays(self, study_id: str, chunk_id: str, arrays: dict[str, np.ndarray],
                     event_id: int) -> None:
        """Count a just accepted chunk's arrays against HELD_ARRAY_BYTES (under the lock)."""
        self._held_arrays.hold(study_id, chunk_id, arrays, event_id)

    def _trim_held_arrays(self) -> None:
        """Drop held arrays over HELD_ARRAY_BYTES once on disk (HeldArrays.trim; under the lock)."""
        self._held_arrays.trim(self._studies, HELD_ARRAY_BYTES)

    def encoded_events(self, study_id: str, after: int = 0,
                       timeout: float = 15.0) -> builtins.list[tuple[int, str, str]]:
        """`events` as (id, kind, data as JSON text): each event is encoded once and the text
        shared by every caller (an LRU of ENCODED_CACHE_BYTES), so N streams of one study cost
        one encoding and one read of its archive, not N."""
        events = self.events_light(study_id, after, timeout)
        texts: dict[int, str] = {}
        with self._encode_lock:  # one caller encodes what is missing; the others then share it
            missing = []
            for event in events:
                text = self._encoded.get((study_id, event.id))
                if text is None:
                    missing.append(event)
                else:
                    self._encoded.move_to_end((study_id, event.id))
                    texts[event.id] = text
            if missing:
                study = self._studies[study_id]
                if any(e.kind == "chunk" and e.data.get("released") for e in missing):
                    missing = hydrate_events(study, missing,
                                             self._event_arrays(study_id, missing))
                for event in missing:
                    text = json_numbers.dumps(event.data, separators=(",", ":"))
                    texts[event.id] = text
                    self._encoded[(study_id, event.id)] = text
                    self._encoded_bytes += len(text)
                while self._encoded_bytes > ENCODED_CACHE_BYTES and len(self._encoded) > 1:
                    _, dropped = self._encoded.popitem(last=False)
                    self._encoded_bytes -= len(dropped)
        return [(e.id, e.kind, texts[e.id]) for e in events]

    def events_light(self, study_id: str, after: int = 0,
                     timeout: float = 15.0) -> builtins.list[StudyEvent]:
        """`events` without filling released chunk events back in (their data is a stub)."""
        # chunk events are served once archived, so their ids survive a crash and restart
        deadline = time.monotonic() + max(timeout, 0.0)
        with self._lock:
            study = self._study(study_id)
            while study.served_events() <= after and not study.final and self._running:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._changed.wait(remaining)
            return list(study.events[max(after, 0):study.served_events()])

    def workers(self) -> builtins.list[WorkerInfo]:
        """Known workers: alive ones first, with the chunks they hold."""
        with self._lock:
            holders = self._queue.holders()
            out = [WorkerInfo(id=w.id, alive=w.alive,
                              chunks_held=[f"{s}/{c}" for s, c in holders.get(w.id, [])],
                              chunks_done=w.chunks_done,
                              results_rejected=w.results_rejected, first_seen=w.first_seen,
                              last_seen=w.last_seen)
                   for w in self._roster.workers.values()]
        out.sort(key=lambda w: (not w.alive, w.id))
        return out

    def archive_problem(self) -> str | None:
        """Why the archive directory cannot take a new study now, or None (blocking: call it from
        a thread). The last archive failure counts for ARCHIVE_PROBLEM_S (or until a study's
        archive is created again); otherwise a probe file is created, written, synced, removed."""
        if self._restoring:
            return "the archive directory is still being read"
        problem = self._archive_problem
        if problem is not None and time.monotonic() - self._archive_problem_at < ARCHIVE_PROBLEM_S:
            return problem
        if self._dir_lock is None or not self._dir_lock.held:
            return "the coordinator does not hold its archive directory"
        probe = self.settings.archive / f".probe-{uuid.uuid4().hex}"
        try:
            fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)
            try:
                os.write(fd, b"\0" * 4096)
                os.fsync(fd)
            finally:
                os.close(fd)
                probe.unlink(missing_ok=True)
        except OSError as exc:
            return f"the archive directory {self.settings.archive} refuses files: " \
                   f"{exc.strerror or exc}"
        return None

    def archive_path(self, study_id: str) -> Path:
        with self._lock:
            self._study(study_id)
        return archive_path(self.settings.archive, study_id)

    def wait(self, study_id: str, timeout: float = 60.0) -> StudyStatus:
        """Block until the study is final or `timeout` s pass; its status."""
        deadline = time.monotonic() + timeout
        with self._lock:
            study = self._study(study_id)
            while not study.final and time.monotonic() < deadline and self._running:
                self._changed.wait(max(deadline - time.monotonic(), 0.0))
            return study.snapshot()

    def wait_for(self, predicate: Any, timeout: float = 30.0) -> bool:
        """Block until `predicate(coordinator)` is true (re-checked on every change) or timeout."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while not predicate(self):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._changed.wait(remaining)
            return True

    def stats(self) -> dict[str, int]:
        """Counters of what the coordinator did and dropped (see STAT_NAMES), plus the gauges
        queries_held, chunks_pending and chunks_leased."""
        with self._lock:
            return {**self._stats, "queries_held": len(self._held),
                    "chunks_pending": self._queue.pending, "chunks_leased": self._queue.leased}

    def variant_arrays(self, study_id: str, index: int) -> dict[str, np.ndarray] | None:
        """Variant `index`'s output arrays over the chunks accepted so far (frequency order)."""
        with self._lock:
            study = self._study(study_id)
            if not 0 <= index < len(study.variants):
                raise IndexError(f"study {study_id} has no variant {index}")
            if not study.released:
                if study.held_chunks() == study.chunks_done:
                    return variant_arrays(study, index)
        if not study.released:
            return variant_arrays(study, index, self._live_arrays(study_id))
        vid = content_hash_at(study.variants, index)
        return variant_arrays(study, index, self._archived_arrays(
            study_id, [c.chunk_id for c in study.plan.values() if c.variant_id == vid]))

    def chunk_log(self, study_id: str) -> builtins.list[ChunkResult]:
        """Accepted results of a study in arrival order (for tests and replay checks)."""
        with self._lock:
            return list(self._study(study_id).accepted)

    def _count(self, name: str, n: int = 1) -> None:
        """Add `n` to the counter `name` (one of STAT_NAMES), wake the waiters; under the lock."""
        self._stats[name] += n
        self._changed.notify_all()

    def _await_restore(self, found: Any = lambda: False) -> None:
        """While the archive directory is read in the background, wait (lock held, released
        while waiting) up to RESTORE_WAIT_S until `found()` or the end of the reading."""
        deadline = time.monotonic() + RESTORE_WAIT_S
        while self._restoring and not found():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            self._changed.wait(remaining)

    def _list_unrestored(self, study_id: str, path: Path, reason: str,
                         meta: dict[str, Any] | None) -> None:
        """List the study of an archive that could not be restored as failed, with why (one
        registered before its registration failed is dropped first)."""
        log.warning("archive %s not restored (study %s listed as failed): %s", path, study_id,
                    reason)
        status = unrestored_status(study_id, path, reason, meta)
        with self._lock:
            self._studies.pop(study_id, None)
            self._unrestored[study_id] = status
            self._changed.notify_all()

    def _study(self, study_id: str) -> Study:
        """The study `study_id`: StudyNotFound, StudyNotRestored for an unrestorable archive."""
        study = self._studies.get(study_id)
        if study is None and study_id in self._unrestored:
            raise StudyNotRestored(study_id, self._unrestored[study_id].error or "")
        if study is None and self._restoring:
            self._await_restore(lambda: study_id in self._studies)
            study = self._studies.get(study_id)
            if study is None and self._restoring:
                raise ArchiveUnavailable(
                    f"study {study_id} is not known yet: the archive directory is still being "
                    "read; retry shortly")
        if study is None:
            raise StudyNotFound(study_id)
        return study

    def _require_running(self) -> None:
        if not self._running:
            raise CoordinatorNotRunning("the coordinator is not running: call start() first")

    def _end_study(self, study: Study, status: str, error: str | None) -> None:
        raise NotImplementedError  # the engine ends studies (cancel notice, archive summary)

    def _design_records(self, study: Study, records: builtins.list[Any]) -> None:
        raise NotImplementedError  # the engine archives and streams a design study's trials

    def _release_dir(self) -> None:
        if self._dir_lock is not None:
            self._dir_lock.release()
            self._dir_lock = None

    def _close_archives(self) -> None:
        """Close every open archive without finishing it (each stays resumable)."""
        with self._lock:
            for study in self._studies.values():
                if study.archive is not None:
                    study.archive.close()
                    study.archive = None
