"""A coordinator restarted on its archive dir: the event ids it served stay the same (SSE resume
with Last-Event-ID keeps working), a study archived to its last chunk is finished as done, and
resumed leftovers do not delay new studies."""

from __future__ import annotations

import threading
from typing import Any

import pytest
import zenoh

from schemas.keys import Keys
from schemas.messages import ChunkResult, ChunkTask, WorkRequest, decode_message
from schemas.status import StudyEvent
from schemas.study import StudyRequest
from services.archive.reader import archive_path, read_archive
from services.archive.writer import ArchiveWriter
from services.bus.sessions import open_session, put
from services.coordinator.engine import Coordinator
from services.coordinator.planning import aligned_chunk_size
from services.settings import Settings
from services.worker import compute

pytestmark = pytest.mark.timeout(90)

CHUNK = aligned_chunk_size(1)  # the smallest chunk (one solver block of frequencies)


def study(chunks: int = 3, name: str = "restart") -> StudyRequest:
    """A small study of `chunks` chunks (one variant)."""
    return StudyRequest.model_validate({
        "name": name, "track": {"sleepers_each_side": 20},
        "frequencies": {"start": 50, "stop": 3000, "count": chunks * CHUNK, "spacing": "log"},
    })


def lease(ghost: zenoh.Session, keys: Keys) -> ChunkTask:
    """One chunk leased to the worker "ghost" (a real work query on the bus)."""
    replies = list(ghost.get(keys.work, payload=WorkRequest(worker_id="ghost").to_bytes(),
                             timeout=10))
    task = decode_message(replies[0].ok.payload.to_bytes())
    assert isinstance(task, ChunkTask), task
    return task


def serve_chunk(coord: Coordinator, ghost: zenoh.Session, keys: Keys,
                await_event: bool = True) -> ChunkTask:
    """Lease one chunk, compute it with the worker's own function, publish it, await acceptance
    (and, with `await_event`, its chunk event, served once the chunk is archived)."""
    task = lease(ghost, keys)
    done = coord.get(task.study_id).chunks_done
    result = ChunkResult(study_id=task.study_id, chunk_id=task.chunk_id, worker_id="ghost",
                         attempt=task.attempt, arrays=compute(task),
                         lease_token=task.lease_token)
    put(ghost, keys.result(task.study_id, task.chunk_id), result.to_bytes())
    assert coord.wait_for(lambda c: c.get(task.study_id).chunks_done > done, timeout=30)
    after = 0
    while await_event:
        events = coord.events(task.study_id, after=after, timeout=10)
        assert events, f"no chunk event for {task.chunk_id}"
        await_event = task.chunk_id not in chunk_ids(events)
        after = events[-1].id
    return task


def seen(coord: Coordinator, study_id: str) -> list[tuple[int, str, dict[str, Any]]]:
    return [(e.id, e.kind, e.data) for e in coord.events(study_id, 0, timeout=0)]


def assert_same_from_every_id(coord: Coordinator, study_id: str,
                              before: list[tuple[int, str, dict[str, Any]]]) -> None:
    """events(after=k) of the restarted coordinator starts with what was served after k."""
    for k in range(len(before) + 1):
        now = [(e.id, e.kind, e.data) for e in coord.events(study_id, after=k, timeout=0)]
        assert now[:len(before) - k] == before[k:], f"events after id {k} differ"


def chunk_ids(events: list[StudyEvent]) -> list[str]:
    return [e.data["chunk_id"] for e in events if e.kind == "chunk"]


def test_event_ids_survive_restarts_and_a_resume_from_any_id_sees_each_chunk_once(
        bus_settings, start_coordinator) -> None:
    settings: Settings = bus_settings()
    keys = Keys(settings.namespace)
    first = Coordinator(settings)
    first.start()
    try:
        status = first.submit(study())
        assert status.chunks_total == 3
        with open_session("client", connect=settings.listen) as ghost:
            serve_chunk(first, ghost, keys)
        before = seen(first, status.id)
    finally:
        first.stop()
    assert [(i, k) for i, k, _ in before] == [(1, "status"), (2, "status"), (3, "chunk"),
                                             (4, "progress")]

    # restart mid-study: the same ids, kinds and data, and no new event until there is news
    second = Coordinator(settings)
    second.start()
    try:
        assert second.get(status.id).status == "queued"
        assert seen(second, status.id) == before
        assert_same_from_every_id(second, status.id, before)
        with open_session("client", connect=settings.listen) as ghost:
            serve_chunk(second, ghost, keys)
        middle = seen(second, status.id)
    finally:
        second.stop()
    # the resumed study said "running" before: it continues with the next chunk at id 5
    assert [(i, k) for i, k, _ in middle[len(before):]] == [(5, "chunk"), (6, "progress")]

    # restart again: still the same; then finish it and restart on the finished archive
    third = start_coordinator(settings)
    assert seen(third, status.id) == middle
    assert_same_from_every_id(third, status.id, middle)
    with open_session("client", connect=settings.listen) as ghost:
        while third.get(status.id).status != "done":
            serve_chunk(third, ghost, keys)
    served = seen(third, status.id)
    assert [e[0] for e in served] == list(range(1, len(served) + 1))
    assert served[-1][1:] == ("status", {"status": "done", "error": None,
                                         "chunks_done": status.chunks_total,
                                         "chunks_total": status.chunks_total})
    for k in range(len(served) + 1):  # a client resuming from any id it was given
        given = chunk_ids([StudyEvent(id=i, kind=kind, data=d) for i, kind, d in served[:k]])
        rest = chunk_ids(third.events(status.id, after=k, timeout=0))
        assert sorted(given + rest) == sorted(third._studies[status.id].plan)  # noqa: SLF001
    third.stop()

    fourth = start_coordinator(settings)
    assert fourth.get(status.id).status == "done"
    assert seen(fourth, status.id) == served
    assert_same_from_every_id(fourth, status.id, served)


def test_study_archived_to_its_last_chunk_is_finished_as_done_on_restart(
        bus_settings, start_coordinator) -> None:
    """The process died after archiving the last chunk, before finishing the archive."""
    settings: Settings = bus_settings()
    keys = Keys(settings.namespace)
    first = Coordinator(settings)
    first.start()
    try:
        status = first.submit(study(chunks=2))
        with open_session("client", connect=settings.listen) as ghost:
            while first.get(status.id).status != "done":
                serve_chunk(first, ghost, keys)
        served = seen(first, status.id)
    finally:
        first.stop()
    # the same archive as it was before finish(): every chunk and progress record, no summary
    path = archive_path(settings.archive, status.id)
    done = read_archive(path)
    path.unlink()
    writer = ArchiveWriter.create(settings.archive, status.id, done.request, done.variants,
                                  done.study.chunk_ids, meta=done.study.meta)
    for chunk in sorted(done.chunks.values(), key=lambda c: c.log_time_ns):
        writer.write_chunk(chunk.to_result(status.id), chunk.variant_id, chunk.frequency_hz)
        writer.write_progress(done.progress[len(writer.chunk_ids) - 1])
    writer.close()
    assert not read_archive(path).complete

    second = start_coordinator(settings)
    restored = second.get(status.id)
    assert (restored.status, restored.chunks_done) == ("done", status.chunks_total)
    assert second.wait(status.id, timeout=0).status == "done"
    assert seen(second, status.id) == served  # "done" at the id it had the first time
    archived = read_archive(path)
    assert archived.complete and archived.summary is not None
    assert (archived.summary.status, archived.summary.chunks_done) == ("done",
                                                                      status.chunks_total)
    assert second.stats()["chunks_pending"] == 0


def test_resumed_studies_do_not_delay_a_new_study(bus_settings, start_coordinator) -> None:
    settings: Settings = bus_settings()
    keys = Keys(settings.namespace)
    first = Coordinator(settings)
    first.start()
    try:
        leftover = first.submit(study(chunks=3, name="leftover"))
    finally:
        first.stop()

    second = start_coordinator(settings)
    assert second.stats()["chunks_pending"] == leftover.chunks_total
    new = second.submit(study(chunks=2, name="mine"))
    with open_session("client", connect=settings.listen) as ghost:
        order = [serve_chunk(second, ghost, keys).study_id for _ in range(new.chunks_total + 1)]
    assert order == [new.id] * new.chunks_total + [leftover.id]
    assert second.get(new.id).status == "done"
    assert second.get(leftover.id).status == "running"


def test_a_chunk_event_is_served_only_once_its_records_are_archived(
        bus_settings, start_coordinator) -> None:
    """Otherwise a crash before the write would give the id a client saw to another chunk."""
    settings: Settings = bus_settings()
    keys = Keys(settings.namespace)
    coord = start_coordinator(settings)
    status = coord.submit(study(chunks=2))
    disk_free = threading.Event()
    coord._archive_jobs.submit(status.id, disk_free.wait, 30.0)  # noqa: SLF001 - a slow disk
    try:
        with open_session("client", connect=settings.listen) as ghost:
            # accepted, its records still queued for the disk: not served yet
            task = serve_chunk(coord, ghost, keys, await_event=False)
            assert [e.kind for e in coord.events(status.id, after=0, timeout=0)] == ["status"] * 2
            assert coord.events(status.id, after=2, timeout=0) == []
            path = archive_path(settings.archive, status.id)
            assert task.chunk_id not in read_archive(path).chunks
    finally:
        disk_free.set()
    events = coord.events(status.id, after=2, timeout=10)
    assert [(e.id, e.kind) for e in events] == [(3, "chunk"), (4, "progress")]
    assert events[0].data["chunk_id"] == task.chunk_id
    assert task.chunk_id in read_archive(archive_path(settings.archive, status.id)).chunks
