"""Garbage, truncated and oversized payloads on every zenoh key the service listens to.

`railsweep serve` runs as a process with its embedded router and one local worker; this test joins
the router as an ordinary zenoh client (as anyone on the bus could) and sends what a buggy or
hostile peer might: on the coordinator's result subscriber, its work queryable and its liveliness
subscriber, and on the workers' cancel subscriber. Each message must be dropped
and logged, and the service must then still compute a study equal to the in-process solve.
"""

from __future__ import annotations

import re
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
import zenoh

from schemas.keys import Keys
from schemas.messages import CancelNotice, ChunkResult, ChunkTask, MalformedMessage, WorkRequest
from services.bus.sessions import open_session, put
from services.logs import BURST
from tests.support.faults import (
    Cluster,
    Server,
    expected_results,
    poll_until,
    same_json,
    study_doc,
    wait_final,
)

pytestmark = pytest.mark.slow

OVERSIZED = 8 * 1024 * 1024  # bytes: far over any real message, well under zenoh's own limit
rng = np.random.default_rng(9)


def _valid_result() -> bytes:
    arrays = {"frequency_hz": np.linspace(100.0, 200.0, 8),
              "point_receptance": np.zeros(8, dtype=complex)}
    return ChunkResult(study_id=uuid.uuid4().hex, chunk_id="c" * 24, worker_id="w",
                       arrays=arrays).to_bytes()


def _garbage(valid: bytes) -> dict[str, bytes]:
    """Named payloads that are not a message the key expects."""
    out = {
        "empty": b"",
        "one byte": b"\x00",
        "random": rng.bytes(1024),
        "json": b'{"study_id": "x", "chunk_id": "y"}',
        "oversized": rng.bytes(OVERSIZED),
        "other kind": CancelNotice(study_id=uuid.uuid4().hex).to_bytes(),
    }
    for cut in (1, 4, len(valid) // 3, len(valid) - 1):
        out[f"cut at {cut}"] = valid[:cut]
    return out


@dataclass
class Bus:
    server: Server
    session: zenoh.Session
    keys: Keys
    cluster: Cluster


@pytest.fixture(scope="module")
def bus(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bus]:
    cluster = Cluster(tmp_path_factory.mktemp("garbage"))
    try:
        server = cluster.serve(connect=False, workers=1)
        server.wait_workers(1)
        with open_session("client", connect=[cluster.router_endpoint]) as session:
            yield Bus(server, session, Keys(cluster.namespace), cluster)
    finally:
        cluster.close()


def _count(bus: Bus, pattern: str) -> int:
    return len(re.findall(pattern, bus.server.proc.log_text()))


def _wait_count(bus: Bus, pattern: str, more: int, what: str, before: int) -> None:
    """Block until the log holds `more` lines matching `pattern` beyond the `before` it had
    (at most BURST of one kind: repeated lines are rate-limited, see services.logs)."""
    poll_until(lambda: _count(bus, pattern) >= before + min(more, BURST), 30, what,
               interval=0.05)


def _stats(bus: Bus) -> dict[str, int]:
    with bus.server.http() as http:
        return dict(http.get("/v1/stats").json())


def _wait_stats(bus: Bus, names: tuple[str, ...], more: int, what: str,
                before: dict[str, int]) -> None:
    """Block until the counters `names` together grew by `more` since `before`."""
    def grown() -> bool:
        now = _stats(bus)
        return sum(now[n] - before[n] for n in names) >= more

    poll_until(grown, 30, what, interval=0.05)


def _still_computes(bus: Bus, name: str) -> None:
    assert bus.server.proc.running()
    doc = study_doc(name)
    with bus.server.http() as http:
        response = http.post("/v1/studies", json=doc)
        assert response.status_code == 202, response.text
        study_id = response.json()["id"]
        final = wait_final(bus.server.url, study_id, timeout=60)
        assert final["status"] == "done", final
        assert same_json(http.get(f"/v1/studies/{study_id}/results").json(),
                         expected_results(doc, study_id))
        workers = http.get("/v1/workers")
        assert workers.status_code == 200
        assert sum(w["alive"] for w in workers.json()["data"]) >= 1


def test_garbage_results_are_dropped_and_logged(bus: Bus) -> None:
    payloads = _garbage(_valid_result())
    sid, cid = uuid.uuid4().hex, "c" * 24
    pattern = r"dropped (malformed )?result|dropped result of unknown chunk"
    before = _count(bus, pattern)
    counted = _stats(bus)
    for payload in payloads.values():
        put(bus.session, bus.keys.result(sid, cid), payload)
    # well-formed results that belong to nothing, or to another key
    put(bus.session, bus.keys.result(sid, cid), _valid_result())
    for odd in ("x" * 200, "%41%42", "a b", "\u00fc"):
        put(bus.session, f"{bus.keys.prefix}/results/{odd}/{cid}", _valid_result())
    _wait_stats(bus, ("results_malformed", "results_foreign"), len(payloads) + 5,
                "every garbage result dropped and counted", counted)
    _wait_count(bus, pattern, len(payloads) + 5, "garbage results logged", before)
    _still_computes(bus, "after garbage results")


def test_garbage_work_queries_get_no_chunk_and_do_not_block(bus: Bus) -> None:
    valid = WorkRequest(worker_id="intruder", capacity=1).to_bytes()
    payloads = _garbage(valid)
    payloads["bad worker id"] = WorkRequest(worker_id="../../etc", capacity=1).to_bytes()
    pattern = r"dropped malformed work query"
    before = _count(bus, pattern)
    counted = _stats(bus)
    for name, payload in payloads.items():
        for reply in bus.session.get(bus.keys.work, payload=payload, timeout=5.0):
            if reply.ok is not None:
                with pytest.raises(MalformedMessage):  # an idle notice at most, never a chunk
                    ChunkTask.from_bytes(reply.ok.payload.to_bytes())
                    pytest.fail(f"{name}: a garbage query was given a chunk")
    _wait_stats(bus, ("queries_malformed",), len(payloads), "every query dropped", counted)
    _wait_count(bus, pattern, len(payloads), "dropped queries logged", before)
    _still_computes(bus, "after garbage queries")


def test_odd_liveliness_tokens_do_not_break_the_worker_list(bus: Bus) -> None:
    odd = ["intruder", "x" * 300, "%20%00", "a.b-c_d", "\u00fc\u00f1\u00ee"]
    tokens = [bus.session.liveliness().declare_token(f"{bus.keys.prefix}/workers/{w}")
              for w in odd]
    with bus.server.http() as http:
        poll_until(lambda: sum(w["alive"] for w in http.get("/v1/workers").json()["data"])
                   == 1 + len(odd), 30, "the odd tokens seen")
        for token in tokens:
            token.undeclare()
        poll_until(lambda: sum(w["alive"] for w in http.get("/v1/workers").json()["data"]) == 1,
                   30, "the odd tokens gone")
    _still_computes(bus, "after odd liveliness tokens")


def test_garbage_cancel_notices_reach_the_worker_and_are_dropped(bus: Bus) -> None:
    payloads = _garbage(CancelNotice(study_id=uuid.uuid4().hex).to_bytes())
    payloads["other kind"] = _valid_result()
    pattern = r"dropped malformed cancel notice"
    before = _count(bus, pattern)
    for payload in payloads.values():
        put(bus.session, bus.keys.cancel(uuid.uuid4().hex), payload)
    _wait_count(bus, pattern, len(payloads), "every cancel notice dropped by the worker", before)
    _still_computes(bus, "after garbage cancel notices")
