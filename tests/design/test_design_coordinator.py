"""A design study through the coordinator in this process (real zenoh, worker threads, MCAP):
the trials match the in-process loop, and a restarted coordinator serves the same events."""

from __future__ import annotations

import uuid
from pathlib import Path

from schemas.study import StudyRequest
from services.coordinator.engine import Coordinator
from services.design.local import solve_variant
from services.design.loop import DesignLoop
from services.settings import Settings
from tests.design.conftest import case
from tests.support.api import free_port
from tests.support.workers import worker_threads

DOC = {**case(500, 1250, absorber={}), "optimize": {
    "parameters": {"absorber.k1": {"low": 1.5e7, "high": 1.6e8, "log": True},
                   "absorber.bottom.mass_per_length": {"low": 4.0, "high": 30.0}},
    "objectives": [{"maximize": "rail_energy_reduction_db", "bands_hz": [500, 1250]},
                   {"minimize": "absorber_mass_per_metre"}],
    "trials": 16, "batch": 4, "seed": 2}}


def test_trials_match_the_in_process_loop_and_restart_serves_the_same_events(
        tmp_path: Path) -> None:
    settings = Settings(listen=[f"tcp/127.0.0.1:{free_port()}"], connect=[],
                        namespace=f"t{uuid.uuid4().hex[:12]}", workers=0, chunk_size=8,
                        archive=tmp_path / "archive", lease_seconds=60.0, max_retries=2)
    request = StudyRequest.model_validate(DOC)
    loop = DesignLoop(request)
    while not loop.done:
        for v in loop.pending():
            loop.solved(v, solve_variant(v))
    with Coordinator(settings) as coord, worker_threads(settings, 2):
        try:
            status = coord.submit(request)
            status = coord.wait(status.id, timeout=120)
            assert status.status == "done", status
            served = coord.results(status.id)
            events = coord.events(status.id, after=0, timeout=1)
        finally:
            coord.drain()  # workers see their stop at once
    assert served["optimization"]["trial_records"] == [r.to_json() for r in loop.records]
    trial_events = [e for e in events if e.kind == "trial"]
    assert [e.data["trial"]["number"] for e in trial_events] != []
    assert sorted(e.data["trial"]["number"] for e in trial_events) == list(range(16))
    # the last event's best so far is the final Pareto front
    assert trial_events[-1].data["best_numbers"] == served["optimization"]["best_numbers"][:20]
    with Coordinator(settings) as again:
        assert again.get(status.id).status == "done"
        assert again.results(status.id) == served
        replayed = again.events(status.id, after=0, timeout=1)
    # Same ids and kinds; trial events exactly as first sent. (A design study's plan grows as
    # batches are asked, and rebuilt status/chunk events give the final chunks_total.)
    assert [(e.id, e.kind) for e in replayed] == [(e.id, e.kind) for e in events]

    def without_total(data: dict) -> dict:
        return {k: v for k, v in data.items() if k != "chunks_total"}

    for old, new in zip(events, replayed, strict=True):
        assert without_total(new.data) == without_total(old.data), (old.id, old.kind)


def test_a_study_whose_every_design_is_invalid_ends_at_once(tmp_path: Path) -> None:
    # Each bound alone fits the study (the schema probes them one at a time), but together a
    # force at z >= 33.5 m lies beyond every 60-sleeper track with spacing <= 0.55 m.
    doc = {**case(500, 630), "optimize": {
        "parameters": {"excitation.z": {"low": 33.5, "high": 34.0},
                       "track.sleeper_spacing": {"low": 0.5, "high": 0.55}},
        "objectives": [{"maximize": "decay_rate_en15461_band_mean"}], "trials": 6, "batch": 3}}
    request = StudyRequest.model_validate(doc)
    settings = Settings(listen=[f"tcp/127.0.0.1:{free_port()}"], connect=[],
                        namespace=f"t{uuid.uuid4().hex[:12]}", workers=0,
                        archive=tmp_path / "archive")
    with Coordinator(settings) as coord:  # no workers: nothing could be computed anyway
        status = coord.submit(request)
        assert coord.wait(status.id, timeout=10).status == "done"
        assert status.chunks_total == 0
        records = coord.results(status.id)["optimization"]["trial_records"]
    assert [r["state"] for r in records] == ["failed"] * 6
    assert all(r["error"].startswith("invalid design") for r in records)
