"""The short load test of the default suite: 4 clients, 10 studies of mixed size, 2 workers.

The same run as tests/soak (tests/soak/load.py), small enough for every CI run (< 60 s).
"""

from __future__ import annotations

import pytest

from tests.soak.load import Reference, run_load
from tests.support.faults import same_json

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


def test_the_in_thread_server_socket_lets_asyncio_disable_nagle() -> None:
    """asyncio sets TCP_NODELAY on accepted connections only for IPPROTO_TCP sockets; without it
    every keep-alive response waited ~40 ms for the delayed ACK (measured 44 ms vs 1 ms)."""
    import socket

    from tests.support.api import listening_socket

    with listening_socket("127.0.0.1", 0) as sock:
        assert sock.proto == socket.IPPROTO_TCP


def test_archive_channel_schemas_are_built_once() -> None:
    """Building the four channel JSON schemas was ~12 of the ~13 ms a submission took."""
    from schemas.messages import ProgressEvent
    from services.archive.writer import _json_schema

    assert _json_schema(ProgressEvent) is _json_schema(ProgressEvent)
