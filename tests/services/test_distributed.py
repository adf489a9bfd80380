"""Distributed execution through real zenoh and spawned worker processes on loopback."""

from __future__ import annotations

import os
import signal

import pytest

from core.solver import solve
from schemas.chunk_check import compact
from schemas.study import StudyRequest
from services.archive.reader import read_archive
from services.coordinator.engine import Coordinator
from services.coordinator.planning import aligned_chunk_size
from services.worker import FAULT_ENV
from tests.services.conftest import alive_workers

pytestmark = pytest.mark.timeout(120)


def small_study(count: int = 640, sleepers: int = 30) -> StudyRequest:
    """Two variants (bare track and with absorbers) over `count` frequencies."""
    return StudyRequest.model_validate({
        "name": "distributed", "track": {"sleepers_each_side": sleepers},
        "frequencies": {"start": 50, "stop": 3000, "count": count, "spacing": "log"},
        "outputs": {"transfer_z": [0.6, 1.2]},
        "variants": [{"absorber": None}, {"absorber": {"model": "beam", "length": 1.2}}],
    })


def assert_bitwise_equal_to_in_process(coord: Coordinator, study_id: str,
                                       request: StudyRequest) -> None:
    for index, variant in enumerate(request.resolve()):
        track, z_force, transfer_z = variant.to_core()
        expected = solve(track, variant.frequency_hz, z_force=z_force, transfer_z=transfer_z)
        got = coord.variant_arrays(study_id, index)
        assert got is not None
        for name, arr in compact(expected.arrays()).items():  # the form workers send
            assert got[name].dtype == arr.dtype and got[name].shape == arr.shape, name
            assert got[name].tobytes() == arr.tobytes(), f"variant {index}: {name} differs"


def assert_each_chunk_once(coord: Coordinator, study_id: str) -> None:
    accepted = [r.chunk_id for r in coord.chunk_log(study_id)]
    status = coord.get(study_id)
    assert len(accepted) == len(set(accepted)) == status.chunks_total
    archived = read_archive(coord.archive_path(study_id))
    assert archived.complete and archived.summary is not None
    assert archived.message_counts["/chunk"] == status.chunks_total
    assert set(archived.chunks) == set(accepted)


def wait_alive(coord: Coordinator, n: int, timeout: float = 60.0) -> set[str]:
    assert coord.wait_for(lambda c: len(alive_workers(c)) >= n, timeout), \
        f"{n} workers did not join in {timeout} s"
    return alive_workers(coord)


def pid_of(worker_id: str) -> int:
    return int(worker_id.rsplit("-", 2)[1])


@pytest.mark.parametrize("n_workers", [1, 2, 3])
def test_results_are_bitwise_equal_to_the_in_process_solve(
        n_workers, bus_settings, start_coordinator, spawn_workers) -> None:
    settings = bus_settings()
    coord = start_coordinator(settings)
    spawn_workers(settings, n_workers)
    ids = wait_alive(coord, n_workers)
    request = small_study()
    status = coord.submit(request)
    per_variant = -(-640 // aligned_chunk_size(settings.chunk_size))
    assert status.chunks_total == 2 * per_variant >= 3 * 2
    final = coord.wait(status.id, timeout=90)
    assert final.status == "done", final.error
    assert_bitwise_equal_to_in_process(coord, status.id, request)
    assert_each_chunk_once(coord, status.id)
    # every worker was waiting when the study arrived, so every one of them got work
    assert {r.worker_id for r in coord.chunk_log(status.id)} == ids


def test_sigkilled_worker_holding_a_chunk_does_not_lose_or_duplicate_work(
        bus_settings, start_coordinator, spawn_workers) -> None:
    settings = bus_settings()
    coord = start_coordinator(settings)
    spawn_workers(settings, 2)
    wait_alive(coord, 2)
    request = small_study(count=2560, sleepers=100)
    status = coord.submit(request)

    def someone_holds_after_progress(c: Coordinator) -> bool:
        return c.get(status.id).chunks_done >= 2 and any(w.chunks_held for w in c.workers())

    assert coord.wait_for(someone_holds_after_progress, timeout=60)
    victim = next(w for w in coord.workers() if w.alive and w.chunks_held)
    os.kill(pid_of(victim.id), signal.SIGKILL)
    final = coord.wait(status.id, timeout=90)
    assert final.status == "done", final.error
    assert victim.id not in alive_workers(coord)
    assert_each_chunk_once(coord, status.id)
    assert_bitwise_equal_to_in_process(coord, status.id, request)


def test_worker_started_mid_study_takes_chunks(bus_settings, start_coordinator,
                                               spawn_workers) -> None:
    settings = bus_settings()
    coord = start_coordinator(settings)
    group = spawn_workers(settings, 1)
    first = wait_alive(coord, 1)
    request = small_study(count=2560, sleepers=100)
    status = coord.submit(request)
    assert coord.wait_for(lambda c: c.get(status.id).chunks_done >= 1, timeout=60)
    # Freeze the first worker so the study cannot finish before the late one has started, however
    # fast the solver is; thaw it once the late worker has delivered a chunk.
    (early,) = group.alive
    assert early.pid is not None
    os.kill(early.pid, signal.SIGSTOP)
    try:
        group.add()
        late = wait_alive(coord, 2) - first
        assert coord.wait_for(
            lambda c: late & {r.worker_id for r in c.chunk_log(status.id)}, timeout=60)
    finally:
        os.kill(early.pid, signal.SIGCONT)
    final = coord.wait(status.id, timeout=90)
    assert final.status == "done", final.error
    by_worker = [r.worker_id for r in coord.chunk_log(status.id)]
    assert late and late <= set(by_worker), "the late worker computed no chunk"
    assert_each_chunk_once(coord, status.id)


def test_a_chunk_that_always_raises_fails_the_study_after_the_retry_limit(
        bus_settings, start_coordinator, spawn_workers) -> None:
    settings = bus_settings(max_retries=2)
    coord = start_coordinator(settings)
    spawn_workers(settings, 2, env={FAULT_ENV: "absorber.k1 exploded (injected)"})
    status = coord.submit(StudyRequest.model_validate({
        "track": {"sleepers_each_side": 30},
        "frequencies": {"start": 50, "stop": 3000, "count": 64}}))
    final = coord.wait(status.id, timeout=60)
    assert final.status == "failed"
    assert final.error == "absorber.k1 exploded (injected)"
    assert final.chunks_done == 0 and final.chunks_total == 1
    assert coord.stats()["chunk_failures"] == 3  # the first attempt and max_retries = 2 retries
    statuses = [e.data["status"] for e in coord.events(status.id) if e.kind == "status"]
    assert statuses[-1] == "failed" and "done" not in statuses
    archived = read_archive(coord.archive_path(status.id))
    assert archived.summary is not None and archived.summary.status == "failed"
    assert archived.summary.error == final.error


def test_embedded_service_starts_and_stops_its_local_workers(bus_settings) -> None:
    from services.local import EmbeddedService

    settings = bus_settings(workers=2)
    embedded = EmbeddedService(settings)
    with embedded as service:
        assert service.wait_for(lambda c: len(alive_workers(c)) == 2, timeout=60)
        status = service.submit(small_study(count=128))
        assert service.wait(status.id, timeout=60).status == "done"
        processes = list(embedded.local.processes)
    assert all(not p.is_alive() for p in processes)
