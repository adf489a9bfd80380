"""Fuzzing the live API from its own OpenAPI document: no 5xx, responses as documented.

The service runs with no workers and a small work cap, so generated studies are only queued.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import positive_data_acceptance

from tests.support.api import LiveService, live_service, service_settings

MAX_EXAMPLES = 15


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    archive = tmp_path_factory.mktemp("archive")
    with live_service(service_settings(archive, workers=0, max_work=5000)) as service:
        yield service


@pytest.fixture(scope="module")
def api_schema(fuzzed: LiveService) -> schemathesis.BaseSchema:
    return schemathesis.openapi.from_url(f"{fuzzed.url}/openapi.json")


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                 HealthCheck.function_scoped_fixture])
def test_responses_conform_and_no_input_makes_the_server_fail(case: schemathesis.Case) -> None:
    # Every default check (no 5xx, documented status codes, content types, schemas, headers)
    # except accepting schema-valid studies: geometry and the work cap are checked beyond what
    # JSON Schema can say, and refused with 422 by design.
    case.call_and_validate(excluded_checks=[positive_data_acceptance], timeout=10)
