"""The work cap of POST /v1/studies is this server's settings.max_work (RAILSWEEP_MAX_WORK), both
ways: raised above the schema's default it admits a larger study, lowered it refuses one, the
refusal naming the field."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest

from schemas.base import DEFAULT_MAX_WORK
from services.settings import Settings
from tests.support.api import PROBLEM_JSON, live_service, service_settings

# 11 variants x 100 000 frequencies: 1 100 000 solved frequencies, over the default cap
BIG_WORK = 11 * 100_000
BIG_STUDY = {
    "name": "over-the-default-cap",
    "frequencies": {"start": 50, "stop": 3000, "count": 100_000, "spacing": "log"},
    "absorber": None,
    "sweep": {"pad.stiffness": [2.0e8 + 1.0e7 * i for i in range(11)]},
}


def _submit(settings: Settings) -> httpx.Response:
    with live_service(settings) as service, httpx.Client(base_url=service.url,
                                                         timeout=60) as http:
        response = http.post("/v1/studies", json=BIG_STUDY)
        if response.status_code == 202:  # nothing computes it (no workers): cancel, then stop
            assert http.delete(f"/v1/studies/{response.json()['id']}").status_code == 200
        return response


def test_a_raised_max_work_admits_a_study_over_the_default(tmp_path: Path) -> None:
    assert BIG_WORK > DEFAULT_MAX_WORK
    response = _submit(service_settings(tmp_path, workers=0, chunk_size=100_000,
                                        max_work=BIG_WORK))
    assert response.status_code == 202, response.text
    assert response.json()["chunks_total"] == 11


@pytest.mark.parametrize("max_work", [DEFAULT_MAX_WORK, BIG_WORK - 1],
                         ids=["default", "just-below"])
def test_a_study_over_max_work_is_refused_naming_the_field(tmp_path: Path, max_work: int) -> None:
    response = _submit(service_settings(tmp_path, workers=0, chunk_size=100_000,
                                        max_work=max_work))
    assert response.status_code == 422
    assert response.headers["content-type"].startswith(PROBLEM_JSON)
    problem = response.json()
    assert [e["field"] for e in problem["errors"]] == ["sweep"]
    assert str(BIG_WORK) in problem["detail"] and str(max_work) in problem["detail"]
