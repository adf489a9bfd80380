"""Hypothesis over real HTTP: study documents at and past the limits get 202 or a clear 422.

Each example takes a valid document (the schema room's bases) and breaks or stretches one leaf:
NaN and infinities (sent as the JSON extensions Python's parser accepts), huge and tiny numbers,
huge strings and lists, deep nesting, wrong types, unknown fields at any depth. The body goes to
`POST /v1/studies` of a `railsweep serve` process (no workers, small work cap). Bodies that are
not JSON at all (deep nesting past the parser, bad UTF-8, truncated) must be 400/413/422.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.schemas.test_invalid_documents import BASES
from tests.support.faults import Cluster

PROBLEM = "application/problem+json"
MAX_BODY = 256 * 1024
LeafPath = tuple[str | int, ...]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    cluster = Cluster(tmp_path_factory.mktemp("documents"))
    try:
        server = cluster.serve(connect=False, env={"RAILSWEEP_MAX_WORK": "2000",
                                                   "RAILSWEEP_MAX_BODY_BYTES": str(MAX_BODY)})
        yield server.url
        assert server.proc.running()
        assert "Traceback" not in server.proc.log_text()
    finally:
        cluster.close()


@pytest.fixture(scope="module")
def http(url: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=url, timeout=30.0) as client:
        yield client


def _leaves(doc: Any, path: LeafPath = ()) -> list[LeafPath]:
    """Paths of every value in `doc` (containers included, the root excluded)."""
    out: list[LeafPath] = [path] if path else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _leaves(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _leaves(v, (*path, i))
    return out


def _set(doc: Any, path: LeafPath, value: Any) -> None:
    for part in path[:-1]:
        doc = doc[part]
    doc[path[-1]] = value


def _nested(depth: int, leaf: Any) -> Any:
    value = leaf
    for i in range(depth):
        value = [value] if i % 2 else {"x": value}
    return value


EXTREME = st.one_of(
    st.sampled_from([float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 5e-324, -0.0,
                     0, -1, 10**40, -(10**40), 2**63, True, False, None, "", [], {}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.text(max_size=40),
    st.text(min_size=5000, max_size=20000).map(str),
    st.lists(st.floats(-1e3, 1e3), min_size=2000, max_size=6000),
    st.integers(5, 120).map(lambda d: _nested(d, 1.0)),
    st.dictionaries(st.text(max_size=8), st.integers(), max_size=4),
)


@st.composite
def stretched(draw: st.DrawFn) -> tuple[str, LeafPath, Any]:
    """(base name, path, document with that path replaced or an unknown key added there)."""
    name = draw(st.sampled_from(sorted(BASES)))
    doc = copy.deepcopy(BASES[name])
    path = draw(st.sampled_from(_leaves(doc)))
    if draw(st.booleans()):
        _set(doc, path, draw(EXTREME))
    else:  # an unknown field next to the chosen leaf (or inside it, if it is an object)
        holder: Any = doc
        for part in path[:-1]:
            holder = holder[part]
        target = holder[path[-1]] if isinstance(holder[path[-1]], dict) else holder
        if isinstance(target, dict):
            target[draw(st.text(min_size=1, max_size=12).filter(lambda k: k not in target))] = 1
        else:
            holder[path[-1]] = draw(EXTREME)
    return name, path, doc


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=stretched())
def test_stretched_documents_get_202_or_a_located_422(http: httpx.Client,
                                                      case: tuple[str, LeafPath, Any]) -> None:
    _name, path, doc = case
    body = json.dumps(doc, allow_nan=True).encode()  # NaN/Infinity tokens on purpose
    response = http.post("/v1/studies", content=body,
                         headers={"Content-Type": "application/json"})
    assert response.status_code < 500, (path, response.text[:500])
    if len(body) > MAX_BODY:
        assert response.status_code == 413
        return
    assert response.status_code in (202, 422), (path, response.status_code, response.text[:300])
    if response.status_code == 422:
        assert response.headers["content-type"] == PROBLEM
        problem = response.json()
        assert problem["status"] == 422 and problem["detail"]
        errors = problem.get("errors")
        assert errors is not None
        assert all(not e["field"].startswith(("body", "query.", "header.")) and e["message"]
                   for e in errors), errors


@settings(max_examples=60, deadline=None)
@given(value=st.recursive(
    st.none() | st.booleans() | st.floats() | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                 max_size=4),
    max_leaves=30))
def test_arbitrary_json_is_never_a_server_error(http: httpx.Client, value: Any) -> None:
    response = http.post("/v1/studies", content=json.dumps(value).encode(),
                         headers={"Content-Type": "application/json"})
    assert response.status_code in (202, 422), response.text[:300]


UNDECODABLE = {
    "deep arrays": b"[" * 100_000 + b"]" * 100_000,
    "deep objects": b'{"a":' * 50_000 + b"1" + b"}" * 50_000,
    "truncated": json.dumps(BASES["case"]).encode()[:-7],
    "bad utf-8": b'{"name": "\xff\xfe"}',
    "nul bytes": b"\x00" * 1000,
    "not json": b"name=case&x=1",
    "empty": b"",
    "lone surrogate": b'{"name": "\\ud800"}',
    "huge number": b'{"name": "n", "frequencies": {"values": [1' + b"0" * 5000 + b"]}}",
}


@pytest.mark.parametrize("body", list(UNDECODABLE.values()), ids=list(UNDECODABLE))
def test_undecodable_bodies_are_client_errors(http: httpx.Client, body: bytes) -> None:
    response = http.post("/v1/studies", content=body, headers={"Content-Type": "application/json"})
    assert response.status_code in (400, 413, 422), (response.status_code, response.text[:300])
    assert response.headers["content-type"] == PROBLEM
