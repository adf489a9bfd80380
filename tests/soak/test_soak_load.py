"""Soak: 10 concurrent clients submit 50 studies of mixed size to one service with 2 workers.

Every study must end done with results equal to the in-process solve, and the service process's
memory must stay bounded (results stream to the archive). Prints studies/minute, submission
latency percentiles and RSS; run with `python -m pytest -m soak tests/soak -q -s` to see them.
"""

from __future__ import annotations

import pytest

from tests.soak.load import Reference, run_load
from tests.support.faults import same_json

pytestmark = [pytest.mark.soak, pytest.mark.timeout(1200)]

MIB = 1024 * 1024
RSS_PEAK_LIMIT = 1024 * MIB  # the service process: router, coordinator, uvicorn, 50 studies
RSS_GROWTH_LIMIT = 256 * MIB  # from after the warm-up study to the end of the run


def test_fifty_studies_from_ten_clients_on_two_workers(tmp_path, capsys) -> None:
    report, finished = run_load(tmp_path, studies=50, clients=10, workers=2)
    with capsys.disabled():
        print(f"\n{report.line()}\n{report.to_json()}")
    (tmp_path / "load-report.json").write_text(report.to_json())
    assert report.studies == 50 and report.statuses == {"done": 50}, report.statuses
    reference = Reference()
    for study_id, (doc, status, served) in finished.items():
        assert status["chunks_done"] == status["chunks_total"]
        assert same_json(served, reference.results(doc, study_id)), doc["name"]
    assert report.rss_peak < RSS_PEAK_LIMIT, report.line()
    assert report.rss_end - report.rss_start < RSS_GROWTH_LIMIT, report.line()


def test_service_memory_stops_growing_once_studies_are_finished(tmp_path, capsys) -> None:
    report, _finished = run_load(tmp_path, studies=20, clients=10, workers=2, rounds=3)
    per_round = [(b - a) / MIB for a, b in zip([report.rss_start, *report.rss_after_round],
                                               report.rss_after_round, strict=False)]
    with capsys.disabled():
        print(f"\n{report.line()}\nRSS growth per round of 20 studies (MiB): "
              + ", ".join(f"{g:.0f}" for g in per_round))
    assert report.statuses == {"done": 60}
    # finished studies release their arrays (the archive holds them): later rounds reuse what
    # the first allocated (measured: +81, then +3 and +1 MiB per round of 20 studies)
    assert all(growth < 8.0 for growth in per_round[1:]), per_round
