"""The work queue: leases, capacity, completion once, requeue on loss, expiry and cancel."""

from __future__ import annotations

import pytest

from services.coordinator.work_queue import WorkQueue


class FakeClock:
    """A clock the test moves by hand (seconds)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def queue(clock: FakeClock) -> WorkQueue:
    q = WorkQueue(lease_seconds=10.0, clock=clock)
    q.add("s", ["c1", "c2", "c3"])
    return q


def test_chunks_are_handed_out_in_order_once(queue: WorkQueue) -> None:
    got = [queue.lease(f"w{i}") for i in range(4)]
    assert [lease.chunk_id for lease in got[:3]] == ["c1", "c2", "c3"]
    assert got[3] is None


def test_adding_a_queued_or_done_chunk_is_harmless(queue: WorkQueue) -> None:
    assert queue.add("s", ["c1", "c4"]) == 1
    lease = queue.lease("w")
    queue.complete("s", lease.chunk_id)
    assert queue.add("s", ["c1"]) == 0
    assert queue.pending == 3


def test_worker_never_holds_more_than_capacity(queue: WorkQueue) -> None:
    assert queue.lease("w", capacity=2) is not None
    assert queue.lease("w", capacity=2) is not None
    assert queue.lease("w", capacity=2) is None
    assert queue.held("w") == ["c1", "c2"]


def test_capacity_counts_what_the_worker_says_it_holds(queue: WorkQueue) -> None:
    assert queue.lease("w", capacity=1) is not None
    assert queue.lease("w", capacity=1) is None
    assert queue.lease("w", capacity=1, held=0) is not None
    assert queue.held("w") == ["c1", "c2"]


def test_completion_is_accepted_once(queue: WorkQueue) -> None:
    queue.lease("w")
    assert queue.complete("s", "c1") is True
    assert queue.complete("s", "c1") is False
    assert queue.held("w") == []


def test_a_result_from_a_worker_without_the_lease_still_counts(queue: WorkQueue) -> None:
    queue.lease("w1")
    queue.requeue_worker("w1")
    assert queue.complete("s", "c1") is True
    assert [queue.lease("w2").chunk_id, queue.lease("w3").chunk_id] == ["c2", "c3"]


def test_lost_worker_chunks_go_back_to_the_front(queue: WorkQueue) -> None:
    queue.lease("w1", capacity=2)
    queue.lease("w1", capacity=2)
    lost = queue.requeue_worker("w1")
    assert sorted(lease.chunk_id for lease in lost) == ["c1", "c2"]
    order = [queue.lease(f"w{i}").chunk_id for i in range(2, 5)]
    assert sorted(order[:2]) == ["c1", "c2"] and order[2] == "c3"
    assert queue.lease_of("s", order[0]).attempt == 2


def test_expired_leases_are_handed_out_again(queue: WorkQueue, clock: FakeClock) -> None:
    queue.lease("w1")
    clock.now = 5.0
    queue.lease("w2")
    assert queue.next_deadline() == 10.0
    clock.now = 10.0
    assert [lease.chunk_id for lease in queue.expire()] == ["c1"]
    assert queue.lease("w3").chunk_id == "c1"
    assert queue.held("w1") == [] and queue.held("w2") == ["c2"]


def test_retry_puts_a_failed_chunk_back(queue: WorkQueue) -> None:
    queue.lease("w")
    queue.retry("s", "c1")
    lease = queue.lease("w")
    assert lease.chunk_id == "c1" and lease.attempt == 2


def test_drop_study_forgets_its_chunks(queue: WorkQueue) -> None:
    queue.add("t", ["c1"])
    queue.lease("w")
    dropped = queue.drop_study("s")
    assert [lease.chunk_id for lease in dropped] == ["c1"]
    assert queue.pending == 1 and queue.held("w") == []
    assert queue.lease("w").study_id == "t"


def test_lease_seconds_must_be_positive() -> None:
    with pytest.raises(ValueError, match="lease_seconds"):
        WorkQueue(lease_seconds=0)


def test_background_chunks_go_out_only_when_nothing_else_is_pending(clock: FakeClock) -> None:
    q = WorkQueue(lease_seconds=10.0, clock=clock)
    q.add("old", ["b1", "b2"], background=True)
    q.add("new", ["n1"])
    first = q.lease("w1")
    assert (first.study_id, first.chunk_id) == ("new", "n1")
    b1 = q.lease("w2")
    assert b1.chunk_id == "b1"
    q.add("newer", ["m1"])
    q.requeue_worker("w2")  # a requeued background chunk stays behind new work
    assert [q.lease(f"x{i}").chunk_id for i in range(3)] == ["m1", "b1", "b2"]
    assert q.lease("x3") is None
    q.drop_study("old")
    assert q.pending == 0 and q.add("old", ["b1"]) == 1
