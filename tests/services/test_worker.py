"""The worker's pull loop against a hand-driven peer on the work key (real zenoh, loopback)."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from core.solver import solve
from schemas.chunk_check import compact
from schemas.keys import Keys
from schemas.messages import CancelNotice, ChunkResult, ChunkTask, IdleReply, WorkRequest
from schemas.study import StudyRequest
from services.bus.sessions import open_session, put
from services.settings import Settings
from services.worker import WAIT_NOTICE_S, Worker, _WaitNotice

pytestmark = pytest.mark.timeout(60)


class ScriptedPeer:
    """A router whose work queryable answers the worker's requests from a script of payloads.

    `None` in the script drops the query without a reply; b"ERR" replies with an error. When the
    script is exhausted it answers IdleReply. Results put by the worker are collected.
    """

    def __init__(self, settings: Settings, script: list[bytes | None]) -> None:
        self.keys = Keys(settings.namespace)
        self.script = list(script)
        self.requests: list[WorkRequest] = []
        self.results: list[ChunkResult] = []
        self.got_result = threading.Condition()
        self.session = open_session("router", listen=settings.listen)
        self.queryable = self.session.declare_queryable(self.keys.work, complete=True)
        self.subscriber = self.session.declare_subscriber(self.keys.results())
        self.threads = [threading.Thread(target=self._serve, daemon=True),
                        threading.Thread(target=self._collect, daemon=True)]
        for t in self.threads:
            t.start()

    def _serve(self) -> None:
        for query in self.queryable:
            with query:
                self.requests.append(WorkRequest.from_bytes(query.payload.to_bytes()))
                payload = self.script.pop(0) if self.script else IdleReply().to_bytes()
                if payload == b"ERR":
                    query.reply_err(b"scripted error")
                elif payload is not None:
                    query.reply(self.keys.work, payload)

    def _collect(self) -> None:
        for sample in self.subscriber:
            with self.got_result:
                self.results.append(ChunkResult.from_bytes(sample.payload.to_bytes()))
                self.got_result.notify_all()

    def wait_results(self, n: int, timeout: float = 30.0) -> list[ChunkResult]:
        with self.got_result:
            assert self.got_result.wait_for(lambda: len(self.results) >= n, timeout)
            return list(self.results)

    def close(self) -> None:
        self.queryable.undeclare()
        self.subscriber.undeclare()
        for t in self.threads:
            t.join(timeout=5)
        self.session.close()


@pytest.fixture
def scripted_peer(bus_settings) -> Iterator:
    peers: list[ScriptedPeer] = []

    def make(settings: Settings, script: list[bytes | None]) -> ScriptedPeer:
        peer = ScriptedPeer(settings, script)
        peers.append(peer)
        return peer

    yield make
    for peer in peers:
        peer.close()


def task_for(study_id: str = "ab" * 16, count: int = 40) -> tuple[ChunkTask, np.ndarray]:
    request = StudyRequest.model_validate({
        "track": {"sleepers_each_side": 30},
        "frequencies": {"start": 100, "stop": 2000, "count": count}})
    variant = request.resolve()[0]
    task = ChunkTask(study_id=study_id, chunk_id="c1", lease_seconds=30,
                     variant=variant.model_dump(mode="json"), frequency_hz=variant.frequency_hz)
    return task, variant


def test_worker_drops_garbage_replies_and_computes_the_next_real_task(
        bus_settings, scripted_peer, thread_workers) -> None:
    settings = bus_settings()
    task, variant = task_for()
    peer = scripted_peer(settings, [
        b"garbage", b"RSWB\x01\x02\x00\x00\xff\xff\xff\xff", b"ERR",
        WorkRequest(worker_id="x").to_bytes(), None, task.to_bytes()])
    worker = thread_workers(settings, worker_id="w-test")
    (result,) = peer.wait_results(1)
    assert result.error is None and result.worker_id == "w-test"
    track, z_force, transfer_z = variant.to_core()
    expected = solve(track, variant.frequency_hz, z_force=z_force, transfer_z=transfer_z)
    for name, arr in compact(expected.arrays()).items():  # as workers send them
        assert result.arrays[name].tobytes() == arr.tobytes(), name
    assert worker.dropped >= 3  # two undecodable replies and one of the wrong kind
    assert all(r.worker_id == "w-test" and r.capacity == 2 and len(r.held) < 2
               for r in peer.requests)


def test_a_task_the_solver_rejects_comes_back_as_an_error_result(
        bus_settings, scripted_peer, thread_workers) -> None:
    settings = bus_settings()
    task, _ = task_for()
    bad = task.model_copy(update={"variant": {**task.variant, "content_hash": "0" * 64}})
    peer = scripted_peer(settings, [bad.to_bytes()])
    thread_workers(settings)
    (result,) = peer.wait_results(1)
    assert result.error is not None and "content_hash" in result.error
    assert result.arrays == {}


def test_garbage_on_the_cancel_key_is_dropped_and_a_cancelled_task_skipped(
        bus_settings, scripted_peer, thread_workers) -> None:
    settings = bus_settings()
    cancelled, _ = task_for(study_id="cd" * 16)
    task, _ = task_for()
    peer = scripted_peer(settings, [])
    worker = thread_workers(settings)
    # the worker declares its liveliness token after its cancel subscriber
    with peer.session.liveliness().declare_subscriber(peer.keys.workers, history=True) as live:
        assert live.recv().kind == zenoh.SampleKind.PUT
    put(peer.session, peer.keys.cancel("s"), b"\x00garbage")
    put(peer.session, peer.keys.cancel(cancelled.study_id),
        CancelNotice(study_id=cancelled.study_id).to_bytes())
    assert worker.wait_control(2, timeout=10)
    assert worker.dropped == 1
    peer.script += [cancelled.to_bytes(), task.to_bytes()]
    (result,) = peer.wait_results(1)
    assert result.study_id == task.study_id


def test_burst_worker_exits_when_there_is_no_work(bus_settings, scripted_peer) -> None:
    settings = bus_settings()
    scripted_peer(settings, [])
    worker = Worker(settings, burst=True)
    assert worker.run() == 0


def test_worker_waits_for_a_router_that_starts_later_and_says_whom_it_waits_for(
        bus_settings, scripted_peer, thread_workers, caplog) -> None:
    settings = bus_settings()
    task, _ = task_for()
    endpoint = settings.listen[0]
    with caplog.at_level(logging.WARNING, logger="services.worker"):
        thread_workers(settings)  # nothing listens yet: it retries with backoff
        deadline = time.monotonic() + 20
        while not any(f"waiting for the zenoh router at {endpoint}" in r.getMessage()
                      and "--connect" in r.getMessage() for r in caplog.records):
            assert time.monotonic() < deadline, [r.getMessage() for r in caplog.records]
            time.sleep(0.05)
        peer = scripted_peer(settings, [task.to_bytes()])
        (result,) = peer.wait_results(1)
    assert result.error is None
    assert any(f"connected to {endpoint}" in r.getMessage() for r in caplog.records)


def test_a_wait_notice_repeats_every_few_seconds_while_the_wait_lasts(caplog) -> None:
    notice = _WaitNotice("waiting for X", every=0.2, grace=0.0)
    with caplog.at_level(logging.WARNING, logger="services.worker"):
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            notice.tick()
            time.sleep(0.01)
        notice.done("got X")
    texts = [r.getMessage() for r in caplog.records]
    assert sum(m.startswith("waiting for X") for m in texts) == 3  # at 0, 0.2 and 0.4 s
    assert texts[-1].startswith("got X after")
    assert WAIT_NOTICE_S <= 10  # "every few seconds" for the real worker


def test_railsweep_worker_command_serves_a_coordinator_and_stops_on_sigterm(
        bus_settings, start_coordinator) -> None:
    settings = bus_settings()
    coord = start_coordinator(settings)
    env = {**os.environ, "RAILSWEEP_NAMESPACE": settings.namespace}
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "worker", "--connect", settings.listen[0]],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        assert coord.wait_for(lambda c: any(w.alive for w in c.workers()), timeout=60)
        request = StudyRequest.model_validate({
            "track": {"sleepers_each_side": 30}, "frequencies": {"start": 100, "stop": 2000,
                                                                 "count": 300}})
        status = coord.submit(request)
        assert coord.wait(status.id, timeout=60).status == "done"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        if proc.stdout is not None:
            proc.stdout.close()
