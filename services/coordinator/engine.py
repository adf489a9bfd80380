"""The coordinator: plans studies into chunks, leases them to pulling workers, collects results.

Bus side (see schemas.keys): a complete queryable on the work key answers each worker's WorkRequest
with one leased ChunkTask, or holds the query up to HOLD_S while there is no work and then answers
IdleReply (so a worker that joins mid-study gets a chunk at once, without busy polling). Results
come back by pub/sub and are accepted once per chunk id. A liveliness subscriber (history on)
requeues the chunks of a worker whose token disappears; expired leases are requeued; a chunk whose
computation raised is retried up to `max_retries` times, then the study fails with the solver's
message.

Threads: one receive loop per zenoh handler (queries, results, liveliness) forwards items to one
engine thread, which owns every change of state (under `_lock`, shared with the API's calls). The
coordinator is the only writer of a study's MCAP archive; on start it rebuilds studies from the
archive directory and resumes unfinished ones with only their missing chunks, as background work:
new studies' chunks are handed out first (so `railsweep run` on an archive dir with leftovers
computes the user's study first). A resumed study keeps the event ids it served before the restart
(see `study_from_archive`): a chunk's events are served only once its records are on disk, so an
id a client saw is never given to another event after a crash. A resumed study whose every chunk
was archived is ended as done at once.
"""

from __future__ import annotations

import builtins
import hashlib
import json
import logging
import queue as queue_mod
import threading
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from schemas.keys import InvalidKeyChunk, Keys
from schemas.messages import (
    CancelNotice,
    ChunkResult,
    ChunkTask,
    IdleReply,
    MalformedMessage,
    ProgressEvent,
    StudySummary,
    WorkRequest,
)
from schemas.status import StudyEvent, StudyStatus, WorkerInfo
from services.archive.reader import ArchiveError, archive_path, read_archive, scan_archive_dir
from services.archive.writer import ArchiveWriter
from services.bus.sessions import open_session, put
from services.coordinator import design as coordination
from services.coordinator.planning import ChunkPlan, aligned_chunk_size, plan_chunks
from services.coordinator.study import (
    Study,
    chunk_event_data,
    hydrate_events,
    now_utc,
    results_document,
    results_inputs,
    study_from_archive,
    variant_arrays,
)
from services.coordinator.work_queue import WorkQueue
from services.settings import Settings

log = logging.getLogger(__name__)

HOLD_S = 2.0  # longest a work query is held while there is nothing to hand out
MAX_CAPACITY = 16  # most chunks one worker may hold, whatever it asks
MAX_DEAD_WORKERS = 64  # lost workers remembered for GET /v1/workers
ARCHIVE_CACHE = 4  # finished studies whose arrays are kept after reading them from the archive
MAX_LOST_IDS = 4096  # lost worker ids remembered to refuse their stale queries
STAT_NAMES = ("tasks_sent", "results_accepted", "results_duplicate", "results_late",
              "results_foreign", "results_malformed", "results_mismatched", "queries_malformed",
              "chunk_failures", "requeued_lost", "requeued_expired")


class StudyNotFound(KeyError):
    """No study with this id (neither live nor archived)."""

    def __str__(self) -> str:
        return f"no study with id {self.args[0]!r}" if self.args else "study not found"


class IdempotencyConflict(ValueError):
    """The Idempotency-Key was used before with a different study document."""


class StudyLimitExceeded(ValueError):
    """The study asks for more work (variants x frequencies) than `max_work` allows."""


class CoordinatorNotRunning(RuntimeError):
    """The coordinator was not started, or has stopped."""


class ArchiveUnavailable(CoordinatorNotRunning):
    """The archive directory refuses new files, so no study can be accepted now (503)."""


@dataclass
class _Worker:
    id: str
    alive: bool
    chunks_done: int
    first_seen: datetime
    last_seen: datetime


@dataclass(eq=False)  # compared and hashed by identity
class _HeldQuery:
    query: zenoh.Query
    request: WorkRequest
    deadline: float
    since: float


def _fingerprint(request: Any) -> str:
    doc = request.model_dump(mode="json")
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


class _ArchiveThread:
    """Runs archive writes in order on one thread, so the engine never waits on disk per chunk.

    `barrier()` waits until everything submitted so far is written (before finishing an archive).
    A write that fails (disk full, I/O error) is recorded in `errors` by study id, reported through
    `on_error(study_id, message)` (which must not take the coordinator's lock), and that study's
    later writes are skipped.
    """

    def __init__(self, on_error: Any) -> None:
        self._jobs: queue_mod.Queue[tuple[str, Any, tuple[Any, ...]] | None] = queue_mod.Queue()
        self.errors: dict[str, str] = {}
        self._on_error = on_error
        self._thread = threading.Thread(target=self._run, name="coordinator-archive",
                                        daemon=True)
        self._thread.start()

    def submit(self, study_id: str, fn: Any, *args: Any) -> None:
        self._jobs.put((study_id, fn, args))

    def barrier(self) -> None:
        self._jobs.join()

    def close(self) -> None:
        self._jobs.put(None)
        self._thread.join(timeout=30.0)

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                study_id, fn, args = job
                if study_id in self.errors:
                    continue
                try:
                    fn(*args)
                except (OSError, ValueError) as exc:
                    message = f"archive write failed: {exc}"
                    log.error("study %s: %s", study_id, message)
                    self.errors[study_id] = message
                    self._on_error(study_id, message)
            finally:
                self._jobs.task_done()


class Coordinator:
    """Registry, work queue, leases and event fan-out of every study (see docs/contracts.md)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.keys = Keys(settings.namespace)
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._queue = WorkQueue(settings.lease_seconds)
        self._studies: dict[str, Study] = {}
        self._idempotency: dict[str, str] = {}
        self._workers: dict[str, _Worker] = {}
        self._lost: dict[str, None] = {}  # ids whose liveliness token went away (in order)
        self._archive_cache: OrderedDict[str, dict[str, dict[str, np.ndarray]]] = OrderedDict()
        self._cache_lock = threading.Lock()
        self._held: list[_HeldQuery] = []
        self._inbox: queue_mod.Queue[tuple[str, Any] | None] = queue_mod.Queue()
        self._threads: list[threading.Thread] = []
        self._archive_jobs: _ArchiveThread | None = None
        self._session: zenoh.Session | None = None
        self._handlers: list[Any] = []
        self._running = False
        self._draining = False
        self._stats: dict[str, int] = dict.fromkeys(STAT_NAMES, 0)

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> Coordinator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Rebuild studies from the archive, open the bus and start the receive/engine threads."""
        if self._running:
            return
        self._draining = False
        self._inbox = queue_mod.Queue()
        self.settings.archive.mkdir(parents=True, exist_ok=True)
        with self._lock:
            self._restore()
        s = self.settings
        try:
            if s.embedded:
                self._session = open_session("router", listen=s.listen, base=s.zenoh_config)
            else:
                self._session = open_session("client", connect=s.connect, base=s.zenoh_config)
        except zenoh.ZError:
            self._close_archives()
            raise
        session = self._session
        queryable = session.declare_queryable(self.keys.work, complete=True)
        results = session.declare_subscriber(self.keys.results())
        liveliness = session.liveliness().declare_subscriber(self.keys.workers, history=True)
        self._handlers = [queryable, results, liveliness]
        self._archive_jobs = _ArchiveThread(
            lambda study_id, message: self._inbox.put(("archive-error", (study_id, message))))
        self._running = True
        for name, handler in (("query", queryable), ("result", results), ("live", liveliness)):
            t = threading.Thread(target=self._receive, args=(name, handler),
                                 name=f"coordinator-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        engine = threading.Thread(target=self._engine, name="coordinator-engine", daemon=True)
        engine.start()
        self._threads.append(engine)
        where = ("router on " + ",".join(s.listen) if s.embedded
                 else "client of " + ",".join(s.connect))
        log.info("coordinator on %s (%s), %d studies known", self.keys.prefix, where,
                 len(self._studies))

    def drain(self) -> None:
        """Answer every held and future work query at once with IdleReply("stopping").

        Called before stopping workers, so none of them waits out a held query.
        """
        with self._lock:
            self._draining = True
            for held in self._held:
                self._reply_idle(held, "stopping")
            self._held.clear()

    def stop(self) -> None:
        """Stop threads, release held queries, close archives (resumable) and the session."""
        if not self._running:
            return
        with self._lock:
            self._running = False
            for held in self._held:
                self._reply_idle(held, "stopping")
            self._held.clear()
            self._changed.notify_all()
        for handler in self._handlers:
            try:
                handler.undeclare()
            except zenoh.ZError as exc:
                log.debug("undeclare failed: %s", exc)
        self._inbox.put(None)
        for t in self._threads:
            t.join(timeout=10.0)
        self._threads.clear()
        self._handlers.clear()
        if self._archive_jobs is not None:
            self._archive_jobs.close()
            self._archive_jobs = None
        self._close_archives()
        if self._session is not None:
            self._session.close()
            self._session = None
        log.info("coordinator stopped")

    def _close_archives(self) -> None:
        """Close every open archive without finishing it (each stays resumable)."""
        with self._lock:
            for study in self._studies.values():
                if study.archive is not None:
                    study.archive.close()
                    study.archive = None

    # ------------------------------------------------------------------ API (docs/contracts.md)

    def submit(self, request: Any, idempotency_key: str | None = None) -> StudyStatus:
        """Plan and queue a study; the same idempotency key and document return the same study."""
        self._require_running()
        fingerprint = _fingerprint(request)
        with self._lock:
            if idempotency_key is not None and idempotency_key in self._idempotency:
                existing = self._studies[self._idempotency[idempotency_key]]
                if existing.fingerprint != fingerprint:
                    raise IdempotencyConflict(
                        "this Idempotency-Key was used for a different study document; use a "
                        "new key for a new study")
                return existing.snapshot()
        design = coordination.is_design(request)
        variants = [] if design else list(request.resolve())
        work = coordination.work(request) if design else sum(v.frequency_count for v in variants)
        if work > self.settings.max_work:
            raise StudyLimitExceeded(
                f"the study asks for {work} solved frequencies over {len(variants)} variants, "
                f"more than max_work = {self.settings.max_work}; split it or coarsen the "
                "frequency grid")
        study_id = uuid.uuid4().hex
        chunk_size = aligned_chunk_size(self.settings.chunk_size)
        plan = plan_chunks([v.content_hash for v in variants], [v.frequency_hz for v in variants],
                           chunk_size)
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
            raise ArchiveUnavailable(
                f"cannot create the study's archive in {self.settings.archive}: "
                f"{exc.strerror or exc}; make the directory writable (RAILSWEEP_ARCHIVE)"
            ) from exc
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
            return self._study(study_id).snapshot()

    def list(self, status: str | None = None, tag: str | None = None, offset: int = 0,
             limit: int = 50) -> tuple[list[StudyStatus], int]:
        """Studies in submission order, filtered by status and tag; (page, total matching)."""
        with self._lock:
            matching = [s for s in self._studies.values()
                        if (status is None or s.status == status)
                        and (tag is None or tag in s.tags)]
            page = matching[max(offset, 0):max(offset, 0) + max(limit, 0)]
            return [s.snapshot() for s in page], len(matching)

    def cancel(self, study_id: str) -> StudyStatus:
        """Cancel a queued or running study (a final one is returned unchanged)."""
        with self._lock:
            study = self._study(study_id)
            if not study.final:
                self._end_study(study, "cancelled", None)
            return study.snapshot()

    def results(self, study_id: str) -> dict[str, Any]:
        """The results document (partial while the study runs)."""
        with self._lock:
            study = self._study(study_id)
            if study.design is not None and not study.released:
                return coordination.results(study)
            if not study.released:
                inputs = results_inputs(study)
        if study.design is not None:
            return coordination.results(study, self._archived_arrays(study_id))
        if study.released:  # final: its arrays are read back from the finished archive
            inputs = results_inputs(study, self._archived_arrays(study_id))
        return results_document(inputs)

    def events(self, study_id: str, after: int = 0,
               timeout: float = 15.0) -> builtins.list[StudyEvent]:
        """Events with id > `after`; blocks until one exists, the study is final, or `timeout`."""
        deadline = time.monotonic() + max(timeout, 0.0)
        with self._lock:
            study = self._study(study_id)
            # chunk events are served once archived, so their ids survive a crash and restart
            while study.served_events() <= after and not study.final and self._running:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._changed.wait(remaining)
            events = list(study.events[max(after, 0):study.served_events()])
            released = study.released
        if released and any(e.kind == "chunk" for e in events):
            events = hydrate_events(study, events, self._archived_arrays(study_id))
        return events

    def workers(self) -> builtins.list[WorkerInfo]:
        """Known workers: alive ones first, with the chunks they hold."""
        with self._lock:
            holders = self._queue.holders()
            out = [WorkerInfo(id=w.id, alive=w.alive,
                              chunks_held=[f"{s}/{c}" for s, c in holders.get(w.id, [])],
                              chunks_done=w.chunks_done, first_seen=w.first_seen,
                              last_seen=w.last_seen)
                   for w in self._workers.values()]
        out.sort(key=lambda w: (not w.alive, w.id))
        return out

    def archive_path(self, study_id: str) -> Path:
        with self._lock:
            self._study(study_id)
        return archive_path(self.settings.archive, study_id)

    # ------------------------------------------------------------------ helpers for callers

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
                return variant_arrays(study, index)
        return variant_arrays(study, index, self._archived_arrays(study_id))

    def _archived_arrays(self, study_id: str) -> dict[str, dict[str, np.ndarray]]:
        """Chunk id -> arrays of a finished study, read from its archive (a few kept cached)."""
        with self._cache_lock:
            hit = self._archive_cache.get(study_id)
            if hit is not None:
                self._archive_cache.move_to_end(study_id)
                return hit
        path = archive_path(self.settings.archive, study_id)
        try:
            archived = read_archive(path)
        except (ArchiveError, OSError) as exc:
            raise ArchiveUnavailable(
                f"the finished archive of study {study_id} cannot be read ({exc}); restore "
                f"{path} from a copy") from exc
        arrays = {chunk_id: chunk.arrays for chunk_id, chunk in archived.chunks.items()}
        with self._cache_lock:
            self._archive_cache[study_id] = arrays
            while len(self._archive_cache) > ARCHIVE_CACHE:
                self._archive_cache.popitem(last=False)
        return arrays

    def chunk_log(self, study_id: str) -> builtins.list[ChunkResult]:
        """Accepted results of a study in arrival order (for tests and replay checks)."""
        with self._lock:
            return list(self._study(study_id).accepted)

    # ------------------------------------------------------------------ receive loops

    def _receive(self, name: str, handler: Any) -> None:
        # ends when the handler is undeclared (the channel closes)
        for item in handler:
            self._inbox.put((name, item))

    def _engine(self) -> None:
        while True:
            timeout = self._next_timeout()
            try:
                item = self._inbox.get(timeout=timeout)
            except queue_mod.Empty:
                item = ("tick", None)
            if item is None:
                return
            kind, obj = item
            with self._lock:
                if not self._running:
                    if kind == "query":
                        obj.drop()
                    continue
                try:
                    if kind == "query":
                        self._on_query(obj)
                    elif kind == "result":
                        self._on_result(obj)
                    elif kind == "live":
                        self._on_liveliness(obj)
                    elif kind == "archive-error":
                        self._on_archive_error(*obj)
                    self._expire_leases()
                    self._dispatch()
                    self._changed.notify_all()  # wait_for() predicates may look at anything
                except Exception as exc:  # noqa: BLE001 - one bad item must not stop the engine
                    log.exception("coordinator engine: %s while handling a %s: %s",
                                  type(exc).__name__, kind, exc)

    def _next_timeout(self) -> float:
        with self._lock:
            now = time.monotonic()
            deadlines = [h.deadline for h in self._held]
            lease = self._queue.next_deadline()
            if lease is not None:
                deadlines.append(lease)
        if not deadlines:
            return 5.0
        return min(max(min(deadlines) - now, 0.0) + 0.001, 5.0)

    # ------------------------------------------------------------------ work queries

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            request = WorkRequest.from_bytes(payload)
            self.keys.worker(request.worker_id)
        except (MalformedMessage, InvalidKeyChunk) as exc:
            log.warning("dropped malformed work query: %s", exc)
            self._stats["queries_malformed"] += 1
            self._changed.notify_all()
            query.drop()
            return
        if request.worker_id in self._lost:
            # a query that overtook its sender's lost token: the sender is gone, no lease for it
            log.info("dropped work query of lost worker %s", request.worker_id)
            query.drop()
            return
        self._seen_worker(request.worker_id)
        now = time.monotonic()
        self._held.append(_HeldQuery(query, request, now + HOLD_S, now))

    def _dispatch(self) -> None:
        """Answer held queries: chunks while there are some, IdleReply when a hold runs out."""
        now = time.monotonic()
        keep: list[_HeldQuery] = []
        # A held query's `held` list ages: chunks whose results came in since are no longer held.
        holding = {h: self._still_held(h.request) for h in self._held}
        # Idle workers first; a worker asking ahead (it still holds chunks) gets one only while
        # at least two are pending, so the last chunks go to whoever is idle (balanced tail).
        for held in sorted(self._held, key=lambda h: holding[h]):
            if self._draining:
                self._reply_idle(held, "stopping")
                continue
            req = held.request
            capacity = min(req.capacity, MAX_CAPACITY)
            count = holding[held]
            lease = None
            if self._queue.pending >= (2 if count else 1):
                lease = self._queue.lease(req.worker_id, capacity=capacity, held=count)
            if lease is not None:
                self._reply_task(held, lease)
            elif count >= capacity:
                self._reply_idle(held, "at-capacity")
            elif held.deadline <= now:
                self._reply_idle(held, "no-work")
            else:
                keep.append(held)
        self._held = keep

    def _still_held(self, request: WorkRequest) -> int:
        """How many of the chunks a request says its worker holds are still leased to it."""
        if not request.held:
            return 0
        leased = set(self._queue.held(request.worker_id))
        return sum(1 for chunk_id in request.held if chunk_id in leased)

    def _reply_task(self, held: _HeldQuery, lease: Any) -> None:
        study = self._studies[lease.study_id]
        chunk = study.plan[lease.chunk_id]
        task = ChunkTask(study_id=study.id, chunk_id=chunk.chunk_id, attempt=lease.attempt,
                         lease_seconds=self.settings.lease_seconds,
                         variant=study.variants[chunk.variants[0]].model_dump(mode="json"),
                         frequency_hz=study.frequencies(chunk))
        with held.query as query:
            query.reply(self.keys.work, task.to_bytes())
        self._stats["tasks_sent"] += 1
        if study.status == "queued":
            study.started = time.monotonic()
            study.done_at_start = study.chunks_done
            study.set_status("running", event=not study.ran)  # a resumed one said so already
            self._changed.notify_all()
        study.workers.add(lease.worker_id)
        log.info("chunk %s/%s (attempt %d, %d freqs) leased to %s", study.id, chunk.chunk_id,
                 lease.attempt, chunk.stop - chunk.start, lease.worker_id)

    def _reply_idle(self, held: _HeldQuery, reason: str) -> None:
        try:
            with held.query as query:
                query.reply(self.keys.work, IdleReply(waited_s=time.monotonic() - held.since,
                                                      reason=reason).to_bytes())
        except zenoh.ZError as exc:
            log.debug("idle reply to %s failed: %s", held.request.worker_id, exc)

    # ------------------------------------------------------------------ results

    def _on_result(self, sample: zenoh.Sample) -> None:
        try:
            result = ChunkResult.from_bytes(sample.payload.to_bytes())
            key_ids = self.keys.parse_result(str(sample.key_expr))
        except (MalformedMessage, InvalidKeyChunk) as exc:
            log.warning("dropped malformed result on %s: %s", sample.key_expr, exc)
            self._count("results_malformed")
            return
        if key_ids != (result.study_id, result.chunk_id):
            log.warning("dropped result for %s/%s published on %s", result.study_id,
                        result.chunk_id, sample.key_expr)
            self._count("results_malformed")
            return
        study = self._studies.get(result.study_id)
        chunk = study.plan.get(result.chunk_id) if study is not None else None
        if study is None or chunk is None:
            log.warning("dropped result of unknown chunk %s/%s", result.study_id, result.chunk_id)
            self._count("results_foreign")
            return
        if chunk.chunk_id in study.results or study.final:
            late = chunk.chunk_id not in study.results
            log.info("ignored %s result %s/%s from %s", "late" if late else "duplicate",
                     study.id, chunk.chunk_id, result.worker_id)
            self._count("results_late" if late else "results_duplicate")
            return
        if result.error is not None:
            self._on_failure(study, chunk, result)
            return
        problem = _check_arrays(result, study.frequencies(chunk))
        if problem:
            log.warning("dropped result %s/%s from %s: %s", study.id, chunk.chunk_id,
                        result.worker_id, problem)
            self._count("results_mismatched")
            self._queue.retry(study.id, chunk.chunk_id)
            return
        self._accept(study, chunk, result)

    def _accept(self, study: Study, chunk: ChunkPlan, result: ChunkResult) -> None:
        self._queue.complete(study.id, chunk.chunk_id)
        self._stats["results_accepted"] += 1
        study.results[chunk.chunk_id] = dict(result.arrays)
        study.accepted.append(result)
        worker = self._workers.get(result.worker_id)
        if worker is not None:
            worker.chunks_done += 1
        if study.archive is not None:
            self._archive_write(study.id, study.archive.write_chunk, result, chunk.variant_id,
                                study.frequencies(chunk))
        study.updated = now_utc()
        study.add_event("chunk", chunk_event_data(study, chunk, result.arrays))
        progress = ProgressEvent(study_id=study.id, chunks_done=study.chunks_done,
                                 chunks_total=study.chunks_total, elapsed_s=study.elapsed(),
                                 eta_seconds=study.eta_seconds())
        event = study.add_event("progress",
                                progress.model_dump(mode="json", exclude={"schema_version"}))
        if study.archive is not None:
            self._archive_write(study.id, study.archive.write_progress, progress)
            self._archive_write(study.id, self._archived, study, event.id)
        else:
            study.archived_id = event.id
        log.info("chunk %s/%s accepted from %s (%d/%d, %.3f s)", study.id, chunk.chunk_id,
                 result.worker_id, study.chunks_done, study.chunks_total, result.elapsed_s)
        if study.design is not None:
            planned, records = coordination.on_chunk(study, chunk)
            self._design_records(study, records)
            if planned:
                self._queue.add(study.id, [c.chunk_id for c in planned])
        if study.chunks_done == study.chunks_total and (
                study.design is None or coordination.done(study)):
            self._end_study(study, "done", None)
        self._changed.notify_all()

    def _design_records(self, study: Study, records: builtins.list[Any]) -> None:
        """Archive and stream a design study's finished trials (event with the best so far)."""
        for record in records:
            event = study.add_event("trial", coordination.trial_event(study, record))
            if study.archive is not None:
                self._archive_write(study.id, study.archive.write_trial, record.to_json())
                self._archive_write(study.id, self._archived, study, event.id)
            else:
                study.archived_id = event.id
            log.info("study %s: trial %d %s %s", study.id, record.number, record.state,
                     list(record.values))

    def _on_failure(self, study: Study, chunk: ChunkPlan, result: ChunkResult) -> None:
        lease = self._queue.lease_of(study.id, chunk.chunk_id)
        if lease is not None and lease.attempt != result.attempt:
            log.info("ignored stale failure of %s/%s attempt %d", study.id, chunk.chunk_id,
                     result.attempt)
            return
        self._stats["chunk_failures"] += 1
        failures = study.failures.get(chunk.chunk_id, 0) + 1
        study.failures[chunk.chunk_id] = failures
        log.warning("chunk %s/%s failed on %s (attempt %d, %d of %d allowed): %s", study.id,
                    chunk.chunk_id, result.worker_id, result.attempt, failures,
                    self.settings.max_retries + 1, result.error)
        if failures > self.settings.max_retries:
            self._end_study(study, "failed", result.error)
        else:
            self._queue.retry(study.id, chunk.chunk_id)
        self._changed.notify_all()

    def _end_study(self, study: Study, status: str, error: str | None) -> None:
        dropped = self._queue.drop_study(study.id)
        if status != "done" and self._session is not None:
            try:
                put(self._session, self.keys.cancel(study.id),
                    CancelNotice(study_id=study.id).to_bytes())
            except zenoh.ZError as exc:
                log.warning("cancel notice of %s not sent: %s", study.id, exc)
        if study.archive is not None:
            if self._archive_jobs is not None:
                self._archive_jobs.barrier()  # every accepted chunk is on disk before the summary
                archive_error = self._archive_jobs.errors.get(study.id)
                if archive_error is not None and status != "cancelled":
                    status, error = "failed", error or archive_error
            self._finish_archive(study, StudySummary(
                study_id=study.id, status=status, chunks_done=study.chunks_done,
                chunks_total=study.chunks_total, elapsed_s=study.elapsed(), error=error,
                workers=sorted(study.workers)))
        study.set_status(status, error)  # type: ignore[arg-type]
        self._changed.notify_all()
        log.info("study %s %s (%d/%d chunks, %d outstanding dropped)%s", study.id, status,
                 study.chunks_done, study.chunks_total, len(dropped),
                 f": {error}" if error else "")

    # ------------------------------------------------------------------ workers and leases

    def _seen_worker(self, worker_id: str) -> _Worker:
        """The worker's record (new ones count as alive until their token says otherwise)."""
        now = now_utc()
        worker = self._workers.get(worker_id)
        if worker is None:
            worker = _Worker(worker_id, worker_id not in self._lost, 0, now, now)
            self._workers[worker_id] = worker
        worker.last_seen = now
        return worker

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        worker_id = self.keys.last_chunk(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT:
            back = self._lost.pop(worker_id, "new") is None
            self._seen_worker(worker_id).alive = True
            log.info("worker %s %s", worker_id, "is back" if back else "joined")
        else:
            worker = self._seen_worker(worker_id)
            worker.alive = False
            self._lost[worker_id] = None
            while len(self._lost) > MAX_LOST_IDS:
                del self._lost[next(iter(self._lost))]
            for held in [h for h in self._held if h.request.worker_id == worker_id]:
                self._held.remove(held)
                held.query.drop()
            lost = self._queue.requeue_worker(worker_id)
            self._stats["requeued_lost"] += len(lost)
            log.warning("worker %s lost; %d chunks requeued: %s", worker_id, len(lost),
                        [f"{lease.study_id}/{lease.chunk_id}" for lease in lost])
            self._forget_dead_workers()
        self._changed.notify_all()

    def _forget_dead_workers(self) -> None:
        dead = [w for w in self._workers.values() if not w.alive]
        for w in sorted(dead, key=lambda w: w.last_seen)[:max(len(dead) - MAX_DEAD_WORKERS, 0)]:
            del self._workers[w.id]

    def _expire_leases(self) -> None:
        for lease in self._queue.expire():
            self._stats["requeued_expired"] += 1
            log.warning("lease of %s/%s held by %s expired; requeued", lease.study_id,
                        lease.chunk_id, lease.worker_id)

    # ------------------------------------------------------------------ archive restore

    def _restore(self) -> None:
        for archived in scan_archive_dir(self.settings.archive):
            try:
                study = study_from_archive(archived, self.settings.chunk_size)
            except ValueError as exc:
                log.warning("archive %s not restored: %s", archived.path, exc)
                continue
            if not study.final:
                try:
                    study.archive = ArchiveWriter.resume(self.settings.archive,
                                                                     study.id)
                except (ArchiveError, OSError) as exc:
                    log.warning("archive %s not resumable: %s", archived.path, exc)
                    continue
                # no new "queued" event: the rebuilt events keep the ids clients already saw
                study.set_status("queued", event=False)
                if study.design is not None:  # trials recovered from archived chunks
                    self._design_records(study, coordination.pending_records(study))
                if not study.missing():  # stopped after its last chunk, before finishing
                    self._end_study(study, "done", None)
                    log.info("study %s: every chunk was archived; finished as done", study.id)
                else:
                    self._queue.add(study.id, study.missing(), background=True)
                    log.info("study %s resumed: %d of %d chunks missing", study.id,
                             len(study.missing()), study.chunks_total)
            self._studies[study.id] = study
            if study.idempotency_key:
                self._idempotency[study.idempotency_key] = study.id

    # ------------------------------------------------------------------ small helpers

    def _archive_write(self, study_id: str, fn: Any, *args: Any) -> None:
        if self._archive_jobs is not None:
            self._archive_jobs.submit(study_id, fn, *args)
        else:
            fn(*args)

    def _finish_archive(self, study: Study, summary: StudySummary) -> None:
        """Finish the study's archive and release the study's arrays (the archive has them); if
        the disk refuses, keep them and leave the archive unfinished (recoverable)."""
        writer, study.archive = study.archive, None
        try:
            writer.finish(summary)
            study.release()
        except (OSError, ValueError) as exc:
            log.error("study %s: archive not finished (%s); it stays recoverable", study.id, exc)
            try:
                writer.close()
            except (OSError, ValueError) as close_exc:
                log.error("study %s: archive not closed: %s", study.id, close_exc)

    def _archived(self, study: Study, event_id: int) -> None:
        """On the archive thread: the records of events up to `event_id` are written; the engine
        wakes the event waiters (this must not take the coordinator's lock)."""
        study.archived_id = max(study.archived_id, event_id)
        self._inbox.put(("wake", None))

    def _on_archive_error(self, study_id: str, message: str) -> None:
        study = self._studies.get(study_id)
        if study is not None and not study.final:
            self._end_study(study, "failed", message)

    def _count(self, name: str) -> None:
        self._stats[name] += 1
        self._changed.notify_all()

    def _study(self, study_id: str) -> Study:
        study = self._studies.get(study_id)
        if study is None:
            raise StudyNotFound(study_id)
        return study

    def _require_running(self) -> None:
        if not self._running:
            raise CoordinatorNotRunning("the coordinator is not running: call start() first")


def _check_arrays(result: ChunkResult, frequency_hz: np.ndarray) -> str | None:
    """Why a result's arrays do not fit its chunk, or None."""
    freq = result.arrays.get("frequency_hz")
    if freq is None or freq.shape != frequency_hz.shape or freq.tobytes() != frequency_hz.tobytes():
        return "its frequency_hz does not match the chunk's"
    n = frequency_hz.size
    for name, arr in result.arrays.items():
        if name not in ("z_force", "transfer_z") and (arr.ndim == 0 or arr.shape[0] != n):
            return f"array {name} has shape {arr.shape}, expected {n} frequencies first"
    return None
