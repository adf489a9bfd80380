"""services.client against a live API (router + coordinator, no workers): errors and waiting."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import pytest

from services.api.main import create_app
from services.client import ApiError, Client, InvalidRequest, NotFound
from tests.support.api import (
    LiveService,
    free_port,
    live_service,
    running,
    service_settings,
    small_study,
)


@pytest.fixture(scope="module")
def svc(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveService]:
    with live_service(service_settings(tmp_path_factory.mktemp("archive"), workers=0)) as service:
        yield service


@pytest.fixture()
def client(svc: LiveService) -> Iterator[Client]:
    with Client(svc.url + "/", timeout=10) as c:  # a trailing slash is fine
        yield c


def test_unknown_study_raises_not_found_a_lookup_error(client: Client) -> None:
    with pytest.raises(LookupError) as caught:
        client.get("0123456789abcdef")
    assert isinstance(caught.value, NotFound)
    assert caught.value.status == 404
    assert caught.value.problem["title"] == "Study not found"


def test_missing_archive_raises_not_found(client: Client, tmp_path: Path) -> None:
    with pytest.raises(NotFound):
        client.download_archive("0123456789abcdef", tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()


def test_invalid_study_raises_invalid_request_with_field_paths(client: Client) -> None:
    doc = small_study()
    doc["track"] = {"sleeper_spacing": -0.6}
    with pytest.raises(ValueError) as caught:
        client.submit(doc)
    assert isinstance(caught.value, InvalidRequest)
    assert [e["field"] for e in caught.value.errors] == ["track.sleeper_spacing"]
    assert "track.sleeper_spacing: " in str(caught.value) and " m" in str(caught.value)


def test_submit_accepts_a_study_request_model(client: Client) -> None:
    from schemas.study import StudyRequest

    status = client.submit(StudyRequest.model_validate(small_study(name="model")))
    assert status["status"] == "queued"
    assert client.get(status["id"])["name"] == "model"


def test_wait_raises_timeout_error_when_the_study_does_not_finish(client: Client) -> None:
    study_id = client.submit(small_study(name="never"))["id"]  # no workers: stays queued
    with pytest.raises(TimeoutError, match="not final"):
        client.wait(study_id, timeout=0.5)


def test_cancel_ends_a_queued_study_and_its_event_stream(client: Client) -> None:
    study_id = client.submit(small_study(name="cancel queued"))["id"]
    assert client.cancel(study_id)["status"] == "cancelled"
    assert client.wait(study_id, timeout=5)["status"] == "cancelled"
    events = list(client.events(study_id))
    assert [e.json()["status"] for e in events if e.event == "status"] == ["queued", "cancelled"]


def test_list_returns_a_page(client: Client) -> None:
    client.submit(small_study(name="listed"))
    page = client.list(status="queued", limit=1)
    assert page["count"] >= 1 and len(page["data"]) == 1
    assert page["data"][0]["status"] == "queued"


def test_api_error_message_names_the_status(client: Client) -> None:
    with pytest.raises(ApiError, match="HTTP 404"):
        client.cancel("0123456789abcdef")


def test_events_resume_after_the_server_drops_the_stream(
        svc: LiveService, client: Client) -> None:
    """A stream cut by a server restart resumes with Last-Event-ID: each event exactly once."""
    port = free_port()
    study_id = client.submit(small_study(name="reconnect"))["id"]
    with contextlib.ExitStack() as first_server:
        url = first_server.enter_context(
            running(create_app(svc.settings, svc.coordinator), port=port, graceful_shutdown_s=1))
        with Client(url) as restarted:
            stream = restarted.events(study_id)
            first = next(stream)
            assert (first.id, first.json()["status"]) == ("1", "queued")
            first_server.close()  # cuts the open stream after the 1 s grace
            with running(create_app(svc.settings, svc.coordinator), port=port):
                client.cancel(study_id)
                rest = list(stream)  # reconnects to the new server on the same port
    assert [(e.id, e.json()["status"]) for e in rest] == [("2", "cancelled")]
