"""The compose topology as separate real processes on 127.0.0.1 (no Docker engine here).

A standalone router (`python -m services.bus.router`), the API as its client (`railsweep serve
--workers 0 --connect ...`, token and namespace from the environment as in docker-compose.yml) and
two workers (`railsweep worker --connect ...`) each in its own process; a study goes in over HTTP
and its results must equal the in-process solver's.
"""

from __future__ import annotations

import json
import secrets
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from numpy.testing import assert_allclose

from core.solver import solve
from schemas.study import StudyRequest
from services.client import Client, Unauthorized
from services.coordinator.planning import solver_block
from tests.support.deployment import REPO, Proc, Processes

pytestmark = pytest.mark.timeout(180)

CLI = "services.cli"
STUDY = REPO / "examples" / "small.json"
# chunks are whole solver blocks; a grid of one block and a bit makes two chunks per variant
BLOCK = solver_block()
READY_S = 60.0  # process start-up on a loaded 2-core machine: imports dominate
STUDY_S = 90.0
LEASE_S = 30.0


@dataclass
class Topology:
    """The running processes and how to reach them."""

    router: Proc
    endpoint: str
    api: Proc
    url: str
    token: str
    workers: list[Proc]
    archive: Path
    procs: Processes

    def client(self) -> Client:
        return Client(self.url, token=self.token, timeout=30.0)


def _wait_workers(client: Client, pids: list[int], timeout: float,
                  gone: tuple[int, ...] = ()) -> list[dict]:
    """Poll /v1/workers until a live worker of each pid in `pids` is listed and none of `gone`
    is (liveliness reaches the coordinator asynchronously); the live workers."""
    deadline = time.monotonic() + timeout
    while True:
        listed = client.workers()["data"]
        alive = [w for w in listed if w["alive"]]
        live = {pid for pid in (*pids, *gone) if any(f"-{pid}-" in w["id"] for w in alive)}
        if live.issuperset(pids) and live.isdisjoint(gone):
            return alive
        if time.monotonic() > deadline:
            raise AssertionError(f"after {timeout} s, want live {pids}, gone {list(gone)}: "
                                 f"{listed}")
        time.sleep(0.1)  # an HTTP poll of the coordinator's view: no event to await from here


@pytest.fixture(scope="module")
def topology(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Topology]:
    archive = tmp_path_factory.mktemp("archive")
    token = secrets.token_urlsafe(16)
    env = {"RAILSWEEP_NAMESPACE": f"deploy{uuid.uuid4().hex[:10]}",
           "RAILSWEEP_CHUNK_SIZE": str(BLOCK),
           # a chunk leased to a vanished worker comes back after this (default 120 s)
           "RAILSWEEP_LEASE_SECONDS": str(LEASE_S)}
    procs = Processes(env)
    try:
        router, endpoint = procs.router()
        api = procs.python("api", CLI, "serve", "--host", "127.0.0.1", "--port", "0",
                           "--workers", "0", "--connect", endpoint, "--archive", str(archive),
                           env={"RAILSWEEP_API_TOKEN": token})
        port = api.wait_for(r"Uvicorn running on http://127\.0\.0\.1:(\d+)", "stderr",
                            READY_S).group(1)
        workers = [procs.python(f"worker-{i}", CLI, "-v", "worker", "--connect", endpoint)
                   for i in range(2)]
        topo = Topology(router, endpoint, api, f"http://127.0.0.1:{port}", token, workers,
                        archive, procs)
        with topo.client() as client:
            _wait_workers(client, [w.pid for w in workers], READY_S)
        yield topo
        # workers, then the API, then the router: each must exit 0 on SIGTERM within the bound
        codes = procs.stop_all()
    finally:
        procs.stop_all()
    assert codes == dict.fromkeys(codes, 0), f"exit codes after SIGTERM (None: killed): {codes}"


def test_api_is_a_client_of_the_standalone_router_and_demands_the_token(
        topology: Topology) -> None:
    with topology.client() as client:
        assert client.ready()
    with Client(topology.url) as anonymous, pytest.raises(Unauthorized):
        anonymous.workers()


def test_both_worker_processes_are_listed_by_the_api(topology: Topology) -> None:
    with topology.client() as client:
        alive = _wait_workers(client, [w.pid for w in topology.workers], 10.0)
    assert len(alive) == 2


def _api_healthcheck(port: int) -> subprocess.CompletedProcess[str]:
    """docker-compose.yml's api healthcheck, run here against 127.0.0.1:`port`."""
    compose = yaml.safe_load((REPO / "docker-compose.yml").read_text(encoding="utf-8"))
    kind, program, *args = compose["services"]["api"]["healthcheck"]["test"]
    assert (kind, program) == ("CMD", "python")
    args = [a.replace("127.0.0.1:8000", f"127.0.0.1:{port}") for a in args]
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=30)


def test_compose_api_healthcheck_passes_on_a_serving_api_and_fails_without_one(
        topology: Topology) -> None:
    assert _api_healthcheck(int(topology.url.rsplit(":", 1)[1])).returncode == 0
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        closed = s.getsockname()[1]  # bound, never listening: connections are refused
        assert _api_healthcheck(closed).returncode != 0


def test_study_through_router_and_workers_equals_the_in_process_solver(
        topology: Topology, tmp_path: Path) -> None:
    doc = json.loads(STUDY.read_text(encoding="utf-8"))
    doc["frequencies"]["count"] = BLOCK + 8
    variants = StudyRequest.model_validate(doc).resolve()
    with topology.client() as client:
        submitted = client.submit(doc)
        assert submitted["chunks_total"] > len(variants), "expected several chunks per variant"
        final = client.wait(submitted["id"], timeout=STUDY_S)
        assert final["status"] == "done", final
        results = client.results(submitted["id"])
        archive = client.download_archive(submitted["id"], tmp_path / "study.mcap")

    assert len(results["variants"]) == len(variants)
    for variant, got in zip(variants, results["variants"], strict=True):
        track, z_force, transfer_z = variant.to_core()
        want = solve(track, variant.frequency_hz, z_force=z_force, transfer_z=transfer_z)
        assert got["complete"] and got["missing"] == []
        assert_allclose(got["frequency_hz"], want.frequency_hz, rtol=0, atol=0)
        point = np.asarray(got["point_receptance"]["re"]) + 1j * np.asarray(
            got["point_receptance"]["im"])
        assert_allclose(point, want.point_receptance, rtol=1e-12, atol=0)
        for j, transfer in enumerate(got["transfer_receptance"]):
            value = np.asarray(transfer["re"]) + 1j * np.asarray(transfer["im"])
            assert transfer["z"] == pytest.approx(want.transfer_z[j])
            assert_allclose(value, want.transfer_receptance[:, j], rtol=1e-12, atol=0)
        assert_allclose(np.asarray(got["decay_rate_5span_db_per_m"], dtype=float),
                        want.decay_rate_5span, rtol=1e-12, atol=0)

    with archive.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count >= submitted["chunks_total"]
    assert list(topology.archive.rglob(f"*{submitted['id']}*.mcap")), \
        "the study's archive lives in the --archive directory"


def test_a_worker_started_later_joins_and_leaves_on_sigterm(topology: Topology) -> None:
    first = [w.pid for w in topology.workers]
    extra = topology.procs.python("worker-extra", CLI, "-v", "worker", "--connect",
                                  topology.endpoint)
    with topology.client() as client:
        assert len(_wait_workers(client, [*first, extra.pid], READY_S)) == 3
        assert extra.stop() == 0, extra.tail()
        assert len(_wait_workers(client, first, 15.0, gone=(extra.pid,))) == 2


def test_a_study_submitted_right_after_a_worker_left_does_not_wait_for_its_lease(
        topology: Topology) -> None:
    # scaling down: the leaving worker's held work query must not be given a lease (it would
    # stall one chunk for RAILSWEEP_LEASE_SECONDS)
    first = [w.pid for w in topology.workers]
    extra = topology.procs.python("worker-leaving", CLI, "-v", "worker", "--connect",
                                  topology.endpoint)
    doc = json.loads(STUDY.read_text(encoding="utf-8"))
    with topology.client() as client:
        _wait_workers(client, [*first, extra.pid], READY_S)
        assert extra.stop() == 0, extra.tail()
        _wait_workers(client, first, 15.0, gone=(extra.pid,))
        submitted = client.submit(doc)
        # two one-chunk variants take well under a second on two live workers
        final = client.wait(submitted["id"], timeout=LEASE_S / 3)
    assert final["status"] == "done"
