"""The load run shared by the soak test and the default suite's short load test (no tests here).

`run_load` starts `railsweep serve` with its embedded router and local workers, lets `clients`
threads (one HTTP connection each) submit their share of the study documents of mixed size,
waits for each over its event stream, fetches every results document, and samples the RSS of the
service process (the serve process itself; its workers are separate processes) throughout. The
results are compared with the in-process `core.solver.solve` afterwards, so that check does not
slow the measured part.
"""

from __future__ import annotations

import json
import statistics
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from core.solver import solve
from schemas.results import build_results_document
from schemas.study import StudyRequest
from services.client import Client
from tests.support.faults import Cluster, rss_bytes, study_doc


def mixed_documents(count: int, seed: int = 9) -> list[dict[str, Any]]:
    """`count` study documents: 1-2 variants x 1-6 chunks each, tracks of 20-60 sleepers a side."""
    rng = np.random.default_rng(seed)
    docs = []
    for i in range(count):
        doc = study_doc(f"load-{i:03d}", chunks_per_variant=int(rng.choice([1, 1, 2, 3, 6])),
                        sleepers=int(rng.choice([20, 30, 60])), variants=int(rng.integers(1, 3)))
        doc["tags"] = ["load", f"client-{i % 10}"]
        docs.append(doc)
    return docs


@dataclass
class LoadReport:
    """What one load run measured (times in s, sizes in bytes)."""

    studies: int
    clients: int
    workers: int
    chunks: int
    wall_s: float
    studies_per_minute: float
    submit_p50_s: float
    submit_p99_s: float
    submit_max_s: float
    rss_start: int
    rss_peak: int
    rss_end: int
    statuses: dict[str, int] = field(default_factory=dict)
    rss_after_round: list[int] = field(default_factory=list)

    def line(self) -> str:
        mib = 1024 * 1024
        return (f"load: {self.studies} studies ({self.chunks} chunks) by {self.clients} clients "
                f"on {self.workers} workers in {self.wall_s:.1f} s = "
                f"{self.studies_per_minute:.1f} studies/min; submit p50 "
                f"{self.submit_p50_s * 1e3:.1f} ms, p99 {self.submit_p99_s * 1e3:.1f} ms, max "
                f"{self.submit_max_s * 1e3:.1f} ms; service RSS {self.rss_start / mib:.0f} -> "
                f"peak {self.rss_peak / mib:.0f} -> end {self.rss_end / mib:.0f} MiB")

    def to_json(self) -> str:
        return json.dumps(asdict(self))


class RssSampler:
    """Samples a process's RSS every `interval` s in a thread until stopped."""

    def __init__(self, pid: int, interval: float = 0.1) -> None:
        self.pid, self.interval = pid, interval
        self.samples: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while True:
            try:
                self.samples.append(rss_bytes(self.pid))
            except (OSError, ValueError):
                return
            if self._stop.wait(self.interval):
                return

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def percentile(values: list[float], q: float) -> float:
    """The q-th percentile (0-100) of `values`, linear interpolation."""
    return float(np.percentile(np.asarray(values), q))


def _client_loop(url: str, docs: list[dict[str, Any]], latencies: list[float],
                 finished: dict[str, tuple[dict[str, Any], dict[str, Any], dict[str, Any]]],
                 errors: list[BaseException], start: threading.Barrier) -> None:
    try:
        with Client(url, timeout=60) as client:
            start.wait()
            ids = []
            for doc in docs:
                t0 = time.perf_counter()
                accepted = client.submit(doc)
                latencies.append(time.perf_counter() - t0)
                ids.append(accepted["id"])
            for doc, study_id in zip(docs, ids, strict=True):
                status = client.wait(study_id, timeout=600)
                finished[study_id] = (doc, status, client.results(study_id))
    except (httpx.HTTPError, TimeoutError, AssertionError, ValueError) as exc:
        errors.append(exc)


def run_load(tmp: Path, *, studies: int, clients: int, workers: int = 2, rounds: int = 1
             ) -> tuple[LoadReport, dict[str, tuple[dict[str, Any], dict[str, Any],
                                                     dict[str, Any]]]]:
    """Run the load `rounds` times over (`studies` each, new documents every round) on one service;
    (report of all rounds, {study id: (document, final status, served results)})."""
    cluster = Cluster(tmp)
    try:
        server = cluster.serve(connect=False, workers=workers)
        server.wait_workers(workers)
        warm = study_doc("warm-up", variants=1)
        with Client(server.url, timeout=60) as client:
            client.wait(client.submit(warm)["id"], timeout=120)
        latencies: list[float] = []
        finished: dict[str, Any] = {}
        errors: list[BaseException] = []
        rss_after_round: list[int] = []
        with RssSampler(server.proc.pid) as rss:
            t0 = time.perf_counter()
            for round_ in range(rounds):
                docs = mixed_documents(studies, seed=9 + round_)
                for doc in docs:
                    doc["name"] = f"r{round_}-{doc['name']}"
                barrier = threading.Barrier(clients + 1, timeout=120)
                threads = [threading.Thread(target=_client_loop,
                                            args=(server.url, docs[i::clients], latencies,
                                                  finished, errors, barrier), daemon=True)
                           for i in range(clients)]
                for t in threads:
                    t.start()
                barrier.wait()
                for t in threads:
                    t.join(timeout=900)
                assert not any(t.is_alive() for t in threads), "a client did not finish"
                rss_after_round.append(rss_bytes(server.proc.pid))
            wall = time.perf_counter() - t0
        if errors:
            raise errors[0]
        statuses: dict[str, int] = {}
        for _doc, status, _results in finished.values():
            statuses[status["status"]] = statuses.get(status["status"], 0) + 1
        report = LoadReport(
            studies=len(finished), clients=clients, workers=workers,
            chunks=sum(s["chunks_total"] for _d, s, _r in finished.values()), wall_s=wall,
            studies_per_minute=60.0 * len(finished) / wall,
            submit_p50_s=statistics.median(latencies), submit_p99_s=percentile(latencies, 99),
            submit_max_s=max(latencies), rss_start=rss.samples[0], rss_peak=max(rss.samples),
            rss_end=rss.samples[-1], statuses=statuses, rss_after_round=rss_after_round)
        assert server.proc.running(), server.proc.log_text()[-3000:]
        return report, finished
    finally:
        cluster.close()


class Reference:
    """In-process solves, cached by variant content hash (the load repeats track sizes)."""

    def __init__(self) -> None:
        self._arrays: dict[str, dict[str, np.ndarray]] = {}

    def results(self, doc: dict[str, Any], study_id: str) -> dict[str, Any]:
        request = StudyRequest.model_validate(doc)
        variants = request.resolve()
        arrays: dict[int | str, Any] = {}
        for v in variants:
            if v.content_hash not in self._arrays:
                track, z_force, transfer_z = v.to_core()
                self._arrays[v.content_hash] = solve(track, v.frequency_hz, z_force=z_force,
                                                     transfer_z=transfer_z).arrays()
            arrays[v.index] = self._arrays[v.content_hash]
        return build_results_document(request, arrays, study_id=study_id, status="done",
                                      variants=variants)
