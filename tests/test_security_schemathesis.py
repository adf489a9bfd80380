"""schemathesis against a token-protected `railsweep serve`: with the token and without it, no
generated request makes the server fail or answer outside its OpenAPI document.

(tests/services/test_api_schemathesis.py fuzzes the open, token-less service.)
"""

from __future__ import annotations

import secrets
from collections.abc import Iterator

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import negative_data_rejection, positive_data_acceptance

from tests.support.faults import Cluster, Server

TOKEN = "fuzz-" + secrets.token_hex(16)
AUTH = {"right": f"Bearer {TOKEN}", "none": None}
MAX_EXAMPLES = 6

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    cluster = Cluster(tmp_path_factory.mktemp("fuzz"))
    try:
        yield cluster.serve(connect=False, env={"RAILSWEEP_API_TOKEN": TOKEN,
                                                "RAILSWEEP_MAX_WORK": "5000"})
    finally:
        cluster.close()


@pytest.fixture(scope="module")
def api_schema(served: Server) -> schemathesis.BaseSchema:
    document = httpx.get(f"{served.url}/openapi.json", headers={"Authorization": AUTH["right"]})
    document.raise_for_status()
    schema = schemathesis.openapi.from_dict(document.json())
    schema.config.update(base_url=served.url)
    return schema


schema = schemathesis.pytest.from_fixture("api_schema")


FUZZ = settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                       HealthCheck.function_scoped_fixture])


def _call(case: schemathesis.Case, auth: str) -> None:
    header = AUTH[auth]
    if case.headers:
        case.headers.pop("Authorization", None)  # ours, not a generated one
    # The Authorization header is set here, not generated, so schemathesis's verdict on whether
    # the request was meant to be refused does not apply; every response check does.
    response = case.call_and_validate(
        headers={"Authorization": header} if header else {}, timeout=10,
        excluded_checks=[positive_data_acceptance, negative_data_rejection])
    if auth != "right" and case.path not in ("/healthz", "/readyz"):
        assert response.status_code == 401, (case.method, case.path, response.status_code)


# POST /v1/studies bodies are fuzzed at length by tests/services/test_api_schemathesis.py and over
# HTTP by tests/test_security_documents.py; without a token any body gets the same 401
@schema.exclude(method="POST").parametrize()
@FUZZ
def test_fuzzed_requests_with_the_token(case: schemathesis.Case) -> None:
    _call(case, "right")


@schema.exclude(method="POST").parametrize()
@FUZZ
def test_fuzzed_requests_without_a_token(case: schemathesis.Case) -> None:
    _call(case, "none")
