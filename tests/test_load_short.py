"""The short load test of the default suite: 4 clients, 10 studies of mixed size, 2 workers.

The same run as tests/soak (tests/soak/load.py), small enough for every CI run (< 60 s).
"""

from __future__ import annotations

import statistics
import time
import uuid

import httpx
import pytest

from tests.soak.load import Reference, run_load
from tests.test_faults_support import same_json

pytestmark = pytest.mark.slow

MIB = 1024 * 1024


def test_concurrent_clients_get_every_study_equal_to_the_solve(tmp_path, capsys) -> None:
    report, finished = run_load(tmp_path, studies=10, clients=4, workers=2)
    with capsys.disabled():
        print(f"\n{report.line()}")
    assert report.statuses == {"done": 10}, report.statuses
    reference = Reference()
    for study_id, (doc, _status, served) in finished.items():
        assert same_json(served, reference.results(doc, study_id)), doc["name"]
    assert report.submit_p99_s < 2.0, report.line()  # submissions never wait for the solving
    assert report.rss_peak < 1024 * MIB, report.line()


@pytest.mark.xfail(strict=True, reason=(
    "services/server.py running(): the listening socket is made with socket.socket(AF_INET, "
    "SOCK_STREAM) (proto 0), so asyncio's _set_nodelay skips the accepted connections (it needs "
    "proto == IPPROTO_TCP); without TCP_NODELAY every keep-alive response waits ~40 ms for the "
    "client's delayed ACK (Nagle). Fix: socket.socket(AF_INET, SOCK_STREAM, IPPROTO_TCP) or "
    "setsockopt(IPPROTO_TCP, TCP_NODELAY, 1) on it"))
def test_in_thread_server_answers_keep_alive_requests_without_a_nagle_delay(tmp_path) -> None:
    from services.api.main import create_app
    from services.coordinator import Coordinator
    from services.server import running
    from services.settings import Settings
    from tests.test_faults_support import free_port

    settings = Settings(listen=[f"tcp/127.0.0.1:{free_port()}"], connect=[], workers=0,
                        namespace=f"n{uuid.uuid4().hex[:10]}", archive=tmp_path / "archive")
    with Coordinator(settings) as coord, running(create_app(settings, coord)) as url, \
            httpx.Client(base_url=url) as http:
        http.get("/healthz")
        times = []
        for _ in range(15):
            t0 = time.perf_counter()
            http.get("/healthz")
            times.append(time.perf_counter() - t0)
    assert statistics.median(times) < 0.02, f"median {statistics.median(times) * 1e3:.1f} ms"


@pytest.mark.xfail(strict=True, reason=(
    "services/archive.py _json_schema: ArchiveWriter.create regenerates the four channel JSON "
    "schemas with pydantic's model_json_schema for every new archive: ~12 of the ~13 ms a "
    "submission takes (0.9 ms with the schemas cached), and it runs under the API's worker "
    "threads for every POST (p50 300-470 ms with 10 concurrent clients in the soak). Fix: cache "
    "it (functools.cache on _json_schema: the models are fixed)"))
def test_a_submission_takes_milliseconds_not_tens_of_them(tmp_path) -> None:
    from schemas.study import StudyRequest
    from services.coordinator import Coordinator
    from services.settings import Settings
    from tests.test_faults_support import free_port, study_doc

    settings = Settings(listen=[f"tcp/127.0.0.1:{free_port()}"], connect=[], workers=0,
                        namespace=f"n{uuid.uuid4().hex[:10]}", archive=tmp_path / "archive")
    docs = [StudyRequest.model_validate(study_doc(f"s{i}", chunks_per_variant=2))
            for i in range(12)]
    with Coordinator(settings) as coord:
        coord.submit(docs[0])
        times = []
        for doc in docs[1:]:
            t0 = time.perf_counter()
            coord.submit(doc)
            times.append(time.perf_counter() - t0)
    assert statistics.median(times) < 0.005, f"median {statistics.median(times) * 1e3:.1f} ms"
