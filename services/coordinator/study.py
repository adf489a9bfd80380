"""One study as the coordinator tracks it: its chunk plan, accepted results, events and state
(its rebuild from an archive is in restore.py).

Chunks are variant x block of frequencies. Variants with the same content hash share their chunks
(computed once, their results serve every such variant). Chunk ids are derived from content
(variant hash and frequency block), so planning the same study again gives the same ids: that is how
a resumed study finds its missing chunks.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from schemas.chunk_check import compact
from schemas.messages import ChunkResult
from schemas.status import FINAL_STATES, StudyEvent, StudyState, StudyStatus
from schemas.study import StudyRequest
from schemas.sweep import content_hash_at, frequency_hz_at, snapshot
from schemas.variant import Variant
from services.archive.writer import ArchiveWriter
from services.coordinator.planning import ChunkPlan

FREQ_CACHE = 32  # variants whose frequency grids a study keeps


def now_utc() -> datetime:
    return datetime.now(UTC)


@dataclass
class Study:
    """Mutable state of one study; the coordinator changes it under its lock."""

    id: str
    request: StudyRequest
    variants: Sequence[Variant]  # a list, or a sweep's SweepVariants
    plan: dict[str, ChunkPlan]
    name: str | None = None
    tags: list[str] = field(default_factory=list)
    status: StudyState = "queued"
    error: str | None = None
    created: datetime = field(default_factory=now_utc)
    updated: datetime = field(default_factory=now_utc)
    # accepted chunk id -> its arrays; None once released (the finished archive holds them) or
    # dropped from memory while running (the flushed archive holds them: registry.HELD_ARRAY_BYTES)
    results: dict[str, dict[str, np.ndarray] | None] = field(default_factory=dict)
    accepted: list[ChunkResult] = field(default_factory=list)  # in arrival order
    released: bool = False
    failures: dict[str, int] = field(default_factory=dict)
    expiries: dict[str, int] = field(default_factory=dict)  # chunk id -> lease expiries
    events: list[StudyEvent] = field(default_factory=list)
    workers: set[str] = field(default_factory=set)
    idempotency_key: str | None = None
    fingerprint: str | None = None
    archive: ArchiveWriter | None = None  # while the study is open
    started: float | None = None  # monotonic s when this process began computing it
    done_at_start: int = 0  # chunks already done when this process began (resume)
    # id of the last chunk/progress event whose archive records are on disk; later chunk events
    # are not served yet, so an id a client saw is never given to another event after a crash
    archived_id: int = 0
    # absorber modes of its variants, by content hash: computed by the first results document
    modes: dict[str, dict[str, Any] | None] = field(default_factory=dict)
    design: Any = None  # services.coordinator.design.DesignState of an optimize/calibrate study
    _grids: dict[int, np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    @property
    def final(self) -> bool:
        return self.status in FINAL_STATES

    @property
    def chunks_total(self) -> int:
        return len(self.plan)

    @property
    def chunks_done(self) -> int:
        return len(self.results)

    def held_chunks(self) -> int:
        """How many accepted chunks have their arrays in memory."""
        return sum(1 for a in self.results.values() if a is not None)

    def release(self) -> None:
        """Drop the per-chunk arrays (results, accepted results) of a final study whose archive
        is finished: they are read back from the archive when asked for."""
        if self.released:
            return
        for chunk_id in self.results:
            self.results[chunk_id] = None
        self.accepted = [r.model_copy(update={"arrays": {}}) for r in self.accepted]
        self.released = True

    def frequencies(self, chunk: ChunkPlan) -> np.ndarray:
        """The chunk's frequencies (Hz; a read-only view). A variant's grid is computed from its
        document on every access, so the last few variants' grids are kept (FREQ_CACHE)."""
        index = chunk.variants[0]
        grid = self._grids.get(index)
        if grid is None:
            grid = frequency_hz_at(self.variants, index)
            grid.flags.writeable = False
            self._grids[index] = grid
            while len(self._grids) > FREQ_CACHE:
                del self._grids[next(iter(self._grids))]
        return grid[chunk.start:chunk.stop]

    def missing(self) -> list[str]:
        """Planned chunk ids without an accepted result, in plan order."""
        return [cid for cid in self.plan if cid not in self.results]

    def elapsed(self) -> float:
        return 0.0 if self.started is None else time.monotonic() - self.started

    def eta_seconds(self) -> float | None:
        """Seconds to completion, linear in the chunks done by this process; None before one."""
        if self.final:
            return 0.0 if self.status == "done" else None
        done_here = self.chunks_done - self.done_at_start
        if self.started is None or done_here <= 0:
            return None
        return self.elapsed() / done_here * (self.chunks_total - self.chunks_done)

    def served_events(self) -> int:
        """How many events may be served: all but the chunk/progress events not yet archived
        (and what follows them); all once the study is final."""
        if self.final:
            return len(self.events)
        for event in self.events[self.archived_id:]:
            if event.kind in ("chunk", "progress", "trial"):
                return event.id - 1
        return len(self.events)

    def add_event(self, kind: str, data: dict[str, Any]) -> StudyEvent:
        event = StudyEvent(id=len(self.events) + 1, kind=kind, data=data)
        self.events.append(event)
        return event

    def set_status(self, status: StudyState, error: str | None = None, *,
                   event: bool = True) -> StudyEvent | None:
        """Change the status; append a "status" event unless `event` is False (a resumed study
        returns to "queued", or runs again, without renumbering what clients already saw)."""
        self.status = status
        self.error = error
        self.updated = now_utc()
        if not event:
            return None
        return self.add_event("status", {"status": status, "error": error,
                                         "chunks_done": self.chunks_done,
                                         "chunks_total": self.chunks_total})

    @property
    def ran(self) -> bool:
        """Whether its events already hold a "running" status event."""
        return any(e.kind == "status" and e.data.get("status") == "running" for e in self.events)

    def snapshot(self) -> StudyStatus:
        return StudyStatus(id=self.id, name=self.name, tags=list(self.tags), status=self.status,
                           chunks_done=self.chunks_done, chunks_total=self.chunks_total,
                           eta_seconds=self.eta_seconds(), error=self.error, created=self.created,
                           updated=self.updated)


ChunkArrays = Mapping[str, Mapping[str, np.ndarray]]


def chunk_event_stub(chunk_id: str, chunks_done: int) -> dict[str, Any]:
    """What a "chunk" event holds in memory: its chunk and count. The arrays are filled in by
    `hydrate_events` when the event is served (from the study's results or its archive), so
    accepting a chunk never encodes its arrays as JSON."""
    return {"chunk_id": chunk_id, "chunks_done": chunks_done, "released": True}


def chunk_event_data(study: Study, chunk: ChunkPlan, arrays: Mapping[str, np.ndarray],
                     chunks_done: int | None = None) -> dict[str, Any]:
    """JSON data of a "chunk" event: which variants, which frequencies, every output array.

    Arrays use the archive's JSON encoding (services.archive.records.encode_array: flat C-order
    values, complex as re/im lists, non-finite values as "NaN"/"Infinity" strings).
    `chunks_done` (default: the study's count now) is the count once this chunk was accepted.
    """
    from services.archive.records import encode_array

    return {
        "chunk_id": chunk.chunk_id,
        "variant_id": chunk.variant_id,
        "variants": list(chunk.variants),
        "start": chunk.start,
        "stop": chunk.stop,
        "chunks_done": study.chunks_done if chunks_done is None else chunks_done,
        "chunks_total": study.chunks_total,
        "frequency_hz": study.frequencies(chunk).tolist(),
        "arrays": {name: encode_array(arr) for name, arr in arrays.items()},
    }


def hydrate_events(study: Study, events: list[StudyEvent],
                   chunk_arrays: ChunkArrays) -> list[StudyEvent]:
    """`events` with the array data of chunk events (stubs, see `chunk_event_stub`) filled in
    from `chunk_arrays` (the study's results or its archived chunks)."""
    out = []
    for event in events:
        if event.kind == "chunk" and event.data.get("released"):
            chunk = study.plan[event.data["chunk_id"]]
            data = chunk_event_data(study, chunk, chunk_arrays[chunk.chunk_id],
                                    event.data["chunks_done"])
            event = StudyEvent(id=event.id, kind="chunk", data=data)
        out.append(event)
    return out


def variant_arrays(study: Study, index: int,
                   chunk_arrays: ChunkArrays | None = None) -> dict[str, np.ndarray] | None:
    """Variant `index`'s arrays over the frequencies computed so far, in frequency order.

    Chunks are joined along the frequency axis (first); `z_force` and `transfer_z` are taken from
    the first chunk. None when no chunk of the variant is in yet. `chunk_arrays` (chunk id ->
    arrays) replaces the study's own results once it was released.
    """
    source = study.results if chunk_arrays is None else chunk_arrays
    vid = content_hash_at(study.variants, index)
    chunks = sorted((c for c in study.plan.values() if c.variant_id == vid and c.chunk_id in
                     study.results and source.get(c.chunk_id) is not None),
                    key=lambda c: c.start)
    if not chunks:
        return None
    # one form of the EN 15461 receptances (|u|^2) even where a resumed study mixes them
    parts = [compact(dict(a)) for c in chunks if (a := source.get(c.chunk_id)) is not None]
    out: dict[str, np.ndarray] = {}
    for name in parts[0]:
        if name in ("z_force", "transfer_z"):
            out[name] = parts[0][name]
        else:
            out[name] = np.concatenate([p[name] for p in parts if name in p], axis=0)
    return out


def results_inputs(study: Study, chunk_arrays: ChunkArrays | None = None) -> dict[str, Any]:
    """What `results_document` needs from a study in flight, gathered quickly (under the
    coordinator's lock); `chunk_arrays` (chunk id -> arrays) replaces the arrays it holds."""
    by_hash: dict[str, list[Mapping[str, np.ndarray]]] = {}
    source = study.results if chunk_arrays is None else chunk_arrays
    for chunk_id in study.results:
        arrays = source.get(chunk_id)
        if arrays is not None:
            by_hash.setdefault(study.plan[chunk_id].variant_id, []).append(arrays)
    return {"request": study.request, "arrays": by_hash, "study_id": study.id,
            "status": study.status, "variants": snapshot(study.variants), "modes": study.modes}


def results_document(inputs: dict[str, Any]) -> dict[str, Any]:
    """The results document (partial while the study runs) from `results_inputs(study)`."""
    from schemas.results import build_results_document

    return build_results_document(inputs["request"], inputs["arrays"],
                                  study_id=inputs["study_id"], status=inputs["status"],
                                  variants=inputs["variants"], modes=inputs["modes"])


