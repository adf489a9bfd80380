"""A failure reported by an earlier attempt of a chunk that was handed out again is ignored.

The first holder's lease expired and the chunk went to another worker; the first holder then
reports an error. That must not count against the chunk (nor requeue it under its new holder).
"""

from __future__ import annotations

import pytest

from schemas.keys import Keys
from schemas.messages import ChunkResult, ChunkTask, WorkRequest, decode_message
from schemas.study import StudyRequest
from services.bus.sessions import open_session, put
from services.worker import compute
from tests.services.test_coordinator_duplicates import STUDY

pytestmark = pytest.mark.timeout(90)


def lease_as(session, keys: Keys, worker_id: str) -> ChunkTask:
    replies = list(session.get(keys.work, payload=WorkRequest(worker_id=worker_id).to_bytes(),
                               timeout=10))
    task = decode_message(replies[0].ok.payload.to_bytes())
    assert isinstance(task, ChunkTask), task
    return task


def test_a_failure_from_an_expired_attempt_is_ignored(bus_settings, start_coordinator) -> None:
    settings = bus_settings(lease_seconds=1.0)
    coord = start_coordinator(settings)
    keys = Keys(settings.namespace)
    status = coord.submit(StudyRequest.model_validate(STUDY))
    with open_session("client", connect=settings.listen) as bus:
        old = lease_as(bus, keys, "slow")
        assert coord.wait_for(lambda c: c.stats()["requeued_expired"] >= 1, timeout=15)
        again = [lease_as(bus, keys, "fast") for _ in range(2)]
        new = next(t for t in again if t.chunk_id == old.chunk_id)
        assert new.attempt > old.attempt
        stale = ChunkResult(study_id=status.id, chunk_id=old.chunk_id, worker_id="slow",
                            attempt=old.attempt, error="RuntimeError: out of memory",
                            lease_token=old.lease_token)
        # one session, in order: once the valid result is in, the stale failure was handled
        put(bus, keys.result(status.id, old.chunk_id), stale.to_bytes())
        done = ChunkResult(study_id=status.id, chunk_id=new.chunk_id, worker_id="fast",
                           attempt=new.attempt, arrays=compute(new),
                           lease_token=new.lease_token)
        put(bus, keys.result(status.id, new.chunk_id), done.to_bytes())
        assert coord.wait_for(lambda c: c.get(status.id).chunks_done >= 1, timeout=15)
    assert coord.stats()["chunk_failures"] == 0
    assert coord.get(status.id).status == "running"
