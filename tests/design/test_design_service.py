"""Design studies through the real service: bad documents are 422 with field paths over HTTP;
a service SIGKILLed mid-optimisation and restarted finishes with the same trials, computing none
of them twice (each chunk archived once)."""

from __future__ import annotations

import json
import re
import signal
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from schemas.study import StudyRequest
from services.archive.reader import archive_path, read_archive
from services.cli.documents import load_results
from services.design.local import solve_variant
from services.design.loop import DesignLoop
from tests.design.conftest import band_frequencies
from tests.support.api import LiveService, live_service, service_settings
from tests.support.faults import (
    Cluster,
    assert_archive_holds_each_chunk_once,
    poll_until,
    status_of,
    wait_final,
)

OPTIMIZE = {"parameters": {"absorber.k1": {"low": 1.5e7, "high": 1.6e8, "log": True},
                           "absorber.loss_factor": {"low": 0.05, "high": 0.6}},
            "objectives": [{"maximize": "decay_rate_en15461_band_mean", "bands_hz": [500, 1250]}],
            "constraints": [{"absorber_mass_per_metre": {"max": 30}}],
            "trials": 24, "batch": 4, "seed": 5}


def design_doc(name: str, sleepers: int = 60, **spec: Any) -> dict[str, Any]:
    return {"name": name, "absorber": {}, "track": {"sleepers_each_side": sleepers},
            "frequencies": {"values": band_frequencies(500, 1250)},
            "optimize": {**OPTIMIZE, **spec}}


@pytest.fixture(scope="module")
def svc(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    archive = tmp_path_factory.mktemp("archive")
    with live_service(service_settings(archive, workers=0)) as service:
        yield service


@pytest.mark.parametrize("edit, field", [
    ({"objectives": [{"maximize": "loudness"}]}, "optimize.objectives.0.maximize"),
    ({"parameters": {"absorber.k1": {"low": 5e7, "high": 2e6}}},
     "optimize.parameters.absorber.k1"),
    ({"parameters": {"absorber.k1": {"low": 0, "high": 2e6, "log": True}}},
     "optimize.parameters.absorber.k1"),
    ({"parameters": {"absorber.spring": {"low": 1, "high": 2}}},
     "optimize.parameters.absorber.spring"),
    ({"objectives": [{"maximize": "decay_rate_en15461_band_mean", "bands_hz": [100, 1250]}]},
     "optimize.objectives.0.bands_hz.0"),
])
def test_bad_optimize_documents_are_422_with_the_field_path(
        svc: LiveService, edit: dict[str, Any], field: str) -> None:
    response = httpx.post(f"{svc.url}/v1/studies", json=design_doc("bad", **edit), timeout=10)
    assert response.status_code == 422, response.text
    assert field in [e["field"] for e in response.json()["errors"]], response.json()


def test_bad_measured_arrays_are_422_with_the_field_path(svc: LiveService) -> None:
    doc = design_doc("bad")
    del doc["optimize"]
    doc["calibrate"] = {"parameters": {"pad.stiffness": {"low": 5e7, "high": 2e9, "log": True}},
                        "measured": {"decay_rate_en15461": {"third_octave_hz": [500, 630],
                                                            "db_per_m": [5.0]}}}
    response = httpx.post(f"{svc.url}/v1/studies", json=doc, timeout=10)
    assert response.status_code == 422, response.text
    fields = [e["field"] for e in response.json()["errors"]]
    assert "calibrate.measured.decay_rate_en15461" in fields


def test_a_study_with_sweep_and_optimize_is_422(svc: LiveService) -> None:
    doc = {**design_doc("bad"), "sweep": {"pad.stiffness": [1e8, 2e8]}}
    response = httpx.post(f"{svc.url}/v1/studies", json=doc, timeout=10)
    assert response.status_code == 422
    assert [e["field"] for e in response.json()["errors"]] == ["optimize"]


def in_process_trials(doc: dict[str, Any]) -> list[dict[str, Any]]:
    loop = DesignLoop(StudyRequest.model_validate(doc))
    while not loop.done:
        for v in loop.pending():
            loop.solved(v, solve_variant(v))
    return [r.to_json() for r in loop.records]


@pytest.mark.slow
def test_a_service_killed_mid_optimisation_resumes_with_the_same_trials_none_recomputed(
        tmp_path: Any) -> None:
    doc = design_doc("killed mid-optimisation", sleepers=120)
    expected = in_process_trials(doc)
    cluster = Cluster(tmp_path)
    try:
        cluster.router()
        api = cluster.serve()
        workers = [cluster.worker(f"worker{i}") for i in range(2)]
        api.wait_workers(2)
        with api.http() as http:
            accepted = http.post("/v1/studies", json=doc).json()
        study_id = accepted["id"]

        def some_trials() -> bool:
            if not archive_path(cluster.archive, study_id).exists():
                return False
            return len(read_archive(archive_path(cluster.archive, study_id)).trials) >= 6

        poll_until(some_trials, 120, "six trials archived")
        for w in workers:
            w.popen.send_signal(signal.SIGSTOP)
        with api.http() as http:
            before = status_of(http, study_id)
        api.proc.kill()
        assert api.proc.popen.returncode == -signal.SIGKILL
        first_log = api.proc.log_text()
        assert before["status"] == "running", before
        for w in workers:
            w.popen.send_signal(signal.SIGCONT)
        api = cluster.serve(name="api2")
        final = wait_final(api.url, study_id, timeout=300)
        assert final["status"] == "done", final
        with api.http() as http:
            served = http.get(f"/v1/studies/{study_id}/results").json()
        assert served["optimization"]["trial_records"] == expected
        with api.http() as http:
            for name in ("history", "params", "best_bands", "decay_rate_bands"):
                plot = http.get(f"/v1/studies/{study_id}/plots/{name}.png")
                assert plot.status_code == 200, (name, plot.text)
                assert plot.content.startswith(b"\x89PNG")
            assert http.get(f"/v1/studies/{study_id}/plots/pareto.png").status_code == 404
        # the archive alone rebuilds the same document (replay --json, plot FILE.mcap)
        rebuilt = load_results(archive_path(cluster.archive, study_id))
        assert json.dumps(rebuilt, sort_keys=True) == json.dumps(served, sort_keys=True)
        archived = read_archive(archive_path(cluster.archive, study_id))
        assert sorted(t["number"] for _, t in archived.trials) == list(range(24))
        # none recomputed: every planned chunk is in the archive exactly once, and the two
        # coordinators together accepted each chunk once (the second only the missing ones)
        assert_archive_holds_each_chunk_once(cluster.archive, study_id, final["chunks_total"])
        logs = first_log + api.proc.log_text()
        accepted_ids = re.findall(rf"chunk {study_id}/(\w+) accepted", logs)
        assert sorted(accepted_ids) == sorted(set(accepted_ids))
        assert len(accepted_ids) == final["chunks_total"]
        assert re.search(rf"study {study_id} resumed", api.proc.log_text())
    finally:
        cluster.close()


def test_a_design_study_can_be_cancelled(svc: LiveService) -> None:
    with httpx.Client(base_url=svc.url, timeout=10) as http:
        accepted = http.post("/v1/studies", json=design_doc("to cancel")).json()
        assert accepted["status"] == "queued"  # no workers: nothing runs
        cancelled = http.delete(f"/v1/studies/{accepted['id']}")
        assert cancelled.status_code == 200, cancelled.text
        assert cancelled.json()["status"] == "cancelled"
        results = http.get(f"/v1/studies/{accepted['id']}/results").json()
    assert results["optimization"]["trials_done"] == 0
    assert results["study"]["status"] == "cancelled"
