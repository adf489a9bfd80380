"""Faults with real processes: the study completes (or fails with a clear reason), every chunk once.

One cluster serves the module: a standalone zenoh router, `railsweep serve --connect` (no local
workers) and two `railsweep worker` processes, all on ephemeral loopback ports. Each test breaks
one part (SIGKILL a worker holding a chunk, SIGKILL the API, restart the router, slow a worker
down) and leaves the cluster whole again for the next.

The straggler is slowed the way `cpulimit` slows a process: SIGSTOP / SIGCONT duty cycling
(signal(7)), so the worker keeps its zenoh link and liveliness token but computes at 2 % of its
speed; the coordinator's lease (RAILSWEEP_LEASE_SECONDS) must hand its chunk to the other one.
"""

from __future__ import annotations

import os
import re
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from tests.support.faults import (
    Cluster,
    Proc,
    Server,
    assert_archive_holds_each_chunk_once,
    expected_results,
    poll_until,
    same_json,
    status_of,
    study_doc,
    wait_final,
    wait_held,
    worker_pid,
)

pytestmark = pytest.mark.slow

LEASE_S = 3.0  # > a warm chunk (0.03-1 s on a busy 2-core machine), < zenoh's 10 s link lease
API_ENV = {"RAILSWEEP_LEASE_SECONDS": str(LEASE_S)}


class Rig:
    """The module's cluster: router, one API, the current workers."""

    def __init__(self, cluster: Cluster) -> None:
        self.cluster = cluster
        self.router: Proc = cluster.router()
        self.api: Server = cluster.serve(env=API_ENV)
        self.workers: list[Proc] = []
        self._n = 0

    def add_worker(self) -> Proc:
        self._n += 1
        proc = self.cluster.worker(f"worker{self._n}")
        self.workers.append(proc)
        return proc

    def worker_by_pid(self, pid: int) -> Proc:
        return next(w for w in self.workers if w.pid == pid)

    def ensure_workers(self, count: int = 2) -> None:
        """`count` running workers, all listed alive by the API."""
        self.workers = [w for w in self.workers if w.running()]
        while len(self.workers) < count:
            self.add_worker()
        self.api.wait_workers(count)

    def restart_api(self) -> None:
        self.api = self.cluster.serve(name=f"api{len(self.cluster.procs)}", env=API_ENV)

    def submit(self, doc: dict[str, Any]) -> dict[str, Any]:
        with self.api.http() as http:
            response = http.post("/v1/studies", json=doc)
        assert response.status_code == 202, response.text
        return dict(response.json())

    def check_done(self, doc: dict[str, Any], accepted: dict[str, Any],
                   timeout: float = 120.0) -> None:
        """The study ends done with results equal to the in-process solve, each chunk once."""
        study_id, total = accepted["id"], accepted["chunks_total"]
        final = wait_final(self.api.url, study_id, timeout=timeout)
        assert final["status"] == "done", final
        assert final["chunks_done"] == final["chunks_total"] == total
        with self.api.http() as http:
            served = http.get(f"/v1/studies/{study_id}/results").json()
        assert same_json(served, expected_results(doc, study_id))
        assert_archive_holds_each_chunk_once(self.cluster.archive, study_id, total)


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    cluster = Cluster(tmp_path_factory.mktemp("faults"))
    try:
        rig = Rig(cluster)
        rig.ensure_workers(2)
        # warm-up: each worker's first chunk loads the compiled solver (seconds)
        rig.check_done(study_doc("warm-up"), rig.submit(study_doc("warm-up")))
        yield rig
    finally:
        cluster.close()


@pytest.fixture
def whole(rig: Rig) -> Rig:
    rig.ensure_workers(2)
    return rig


def _chunks_done(rig: Rig, study_id: str, at_least: int) -> None:
    def reached() -> bool:
        with rig.api.http() as http:
            return status_of(http, study_id)["chunks_done"] >= at_least

    poll_until(reached, 60, f"{at_least} chunks of {study_id} done")


@contextmanager
def frozen(procs: list[Proc]) -> Iterator[None]:
    """SIGSTOP `procs` for the block (shorter than zenoh's 10 s link lease), SIGCONT after.

    Warm chunks take tenths of a second: freezing the workers is what makes "mid-study" and
    "while holding a chunk" certain at the moment the fault lands.
    """
    for p in procs:
        os.kill(p.pid, signal.SIGSTOP)
    try:
        yield
    finally:
        for p in procs:
            if p.running():
                os.kill(p.pid, signal.SIGCONT)


def _long_study(name: str) -> dict[str, Any]:
    """16 chunks of a few tenths of a second each: seconds of work for two workers."""
    doc = study_doc(name, chunks_per_variant=8, sleepers=120)
    doc["variants"] = [{"name": f"{m} m absorber", "absorber": {"model": "beam", "length": m}}
                       for m in (1.0, 1.2)]
    return doc


def _held_by(rig: Rig, worker_id: str) -> list[str]:
    with rig.api.http() as http:
        data = http.get("/v1/workers").json()["data"]
    return next(w["chunks_held"] for w in data if w["id"] == worker_id)


def test_worker_sigkilled_while_holding_a_chunk(whole: Rig) -> None:
    doc = study_doc("worker killed", chunks_per_variant=3)
    accepted = whole.submit(doc)
    holder = next(iter(wait_held(whole.api)))
    victim = whole.worker_by_pid(worker_pid(holder))
    with frozen([victim]):
        held = _held_by(whole, holder)  # it cannot finish them now
        victim.kill()
    assert victim.popen.returncode == -signal.SIGKILL
    whole.check_done(doc, accepted)
    log = whole.api.proc.log_text()
    for chunk in held:
        assert re.search(rf"worker {holder} lost; [1-9]\d* chunks requeued: .*{chunk}", log), \
            f"{chunk}, held by the killed worker, was not requeued on the loss of its token"


def test_api_sigkilled_mid_study_resumes_from_its_archive(whole: Rig) -> None:
    doc = _long_study("api killed")
    accepted = whole.submit(doc)
    _chunks_done(whole, accepted["id"], 2)
    with frozen(whole.workers):
        with whole.api.http() as http:
            before = status_of(http, accepted["id"])
        whole.api.proc.kill()
        assert whole.api.proc.popen.returncode == -signal.SIGKILL
        assert before["status"] == "running", before
        whole.restart_api()
        # serve reads its archive directory in the background, once HTTP is up
        resumed = rf"study {accepted['id']} resumed: [1-9]\d* of " \
                  rf"{accepted['chunks_total']} chunks missing"
        poll_until(lambda: re.search(resumed, whole.api.proc.log_text()), 30, "the resume")
    whole.check_done(doc, accepted)
    whole.api.wait_workers(2)  # the running workers found the new coordinator by themselves


def test_router_restarted_mid_study_everyone_reconnects(whole: Rig) -> None:
    doc = _long_study("router restarted")
    accepted = whole.submit(doc)
    _chunks_done(whole, accepted["id"], 2)
    with frozen(whole.workers):
        with whole.api.http() as http:
            assert status_of(http, accepted["id"])["status"] == "running"
        whole.router.kill()
        whole.router = whole.cluster.router(name=f"router{len(whole.cluster.procs)}")
    # nobody was restarted but the router: API and workers reconnect on their own
    whole.check_done(doc, accepted, timeout=90)
    whole.api.wait_workers(2, timeout=30)
    doc2 = study_doc("after the router restart")
    whole.check_done(doc2, whole.submit(doc2))


class DutyCycle:
    """Run a process at `on` of its speed: SIGSTOP it, SIGCONT it briefly, repeat (cpulimit)."""

    def __init__(self, pid: int, period_s: float = 1.0, on: float = 0.02) -> None:
        self.pid, self.period_s, self.on = pid, period_s, on
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.is_set():
            os.kill(self.pid, signal.SIGSTOP)
            if self.stop.wait(self.period_s * (1 - self.on)):
                break
            os.kill(self.pid, signal.SIGCONT)
            self.stop.wait(self.period_s * self.on)
        os.kill(self.pid, signal.SIGCONT)

    def __enter__(self) -> DutyCycle:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(timeout=5)


def test_straggler_worker_does_not_hold_the_study_hostage(whole: Rig) -> None:
    doc = _long_study("straggler")  # chunks of tenths of a second: a straggler needs seconds
    straggler = whole.workers[0]
    holder = next(w["id"] for w in whole.api.wait_workers(2)
                  if worker_pid(w["id"]) == straggler.pid)
    # slowed before the study arrives: the coordinator leases it a chunk it cannot finish in time
    with DutyCycle(straggler.pid):
        accepted = whole.submit(doc)
        study_id = accepted["id"]
        final = wait_final(whole.api.url, study_id, timeout=90)
        assert final["status"] == "done", final
        # finished while the straggler was still crawling: its chunk was handed out again
        log = whole.api.proc.log_text()
        assert re.search(rf"lease of {study_id}/\S+ held by {holder} expired; requeued", log)
    whole.check_done(doc, accepted)

    # once back to speed the straggler delivers its stale copy: ignored, not archived twice
    def ignored() -> bool:
        return bool(re.search(rf"ignored (late|duplicate) result {study_id}/\S+ from {holder}",
                              whole.api.proc.log_text()))

    poll_until(ignored, 60, "the straggler's late result being ignored")
    assert_archive_holds_each_chunk_once(whole.cluster.archive, study_id,
                                         accepted["chunks_total"])


def _limited_api(rig: Rig, name: str, archive: Path, prefix: list[str]) -> Server:
    """Replace the module's API by one started under `prefix` (setpriv/prlimit) on `archive`."""
    rig.api.proc.stop()
    return rig.cluster.serve(name=name, env=API_ENV, prefix=prefix, archive=archive)
