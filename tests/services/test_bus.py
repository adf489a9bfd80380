"""Settings from flags and RAILSWEEP_* variables, and the zenoh config builder and sessions."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from services.bus.sessions import open_session, put, zenoh_config
from services.settings import Settings
from tests.services.conftest import free_port


def test_defaults_are_the_documented_embedded_setup(monkeypatch) -> None:
    for name in ("LISTEN", "CONNECT", "WORKERS", "NAMESPACE", "API_TOKEN"):
        monkeypatch.delenv(f"RAILSWEEP_{name}", raising=False)
    s = Settings()
    assert s.listen == ["tcp/127.0.0.1:7447"] and s.connect == [] and s.embedded
    assert s.host == "127.0.0.1" and s.port == 8000 and s.max_work == 1_000_000
    assert s.workers >= 1 and s.api_token is None and str(s.archive) == "archive"


def test_environment_variables_are_read(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("RAILSWEEP_CONNECT", "tcp/10.0.0.5:7447, tcp/10.0.0.6:7447")
    monkeypatch.setenv("RAILSWEEP_NAMESPACE", "lab-2")
    monkeypatch.setenv("RAILSWEEP_WORKERS", "0")
    monkeypatch.setenv("RAILSWEEP_CHUNK_SIZE", "1024")
    monkeypatch.setenv("RAILSWEEP_ARCHIVE", str(tmp_path))
    monkeypatch.setenv("RAILSWEEP_API_TOKEN", "s3cret")
    s = Settings()
    assert s.connect == ["tcp/10.0.0.5:7447", "tcp/10.0.0.6:7447"] and not s.embedded
    assert s.namespace == "lab-2" and s.workers == 0 and s.chunk_size == 1024
    assert s.archive == tmp_path and s.api_token.get_secret_value() == "s3cret"
    assert "s3cret" not in repr(s)
    assert s.worker_endpoints() == s.connect


def test_flags_override_the_environment(monkeypatch) -> None:
    monkeypatch.setenv("RAILSWEEP_WORKERS", "3")
    assert Settings(workers=1).workers == 1


@pytest.mark.parametrize("field, value", [
    ("listen", "127.0.0.1:7447"), ("connect", "tcp/host"), ("namespace", "a/b"),
    ("namespace", "*"), ("workers", -1), ("chunk_size", 0), ("port", 70000),
    ("lease_seconds", 0), ("max_retries", -1), ("max_work", 0),
])
def test_bad_values_fail_at_start(field, value) -> None:
    with pytest.raises(ValidationError, match=field):
        Settings(**{field: value})


def test_local_workers_connect_to_loopback_when_the_router_listens_on_all_interfaces() -> None:
    s = Settings(listen="tcp/0.0.0.0:7500")
    assert s.worker_endpoints() == ["tcp/127.0.0.1:7500"]


def test_settings_survive_the_trip_to_a_spawned_worker() -> None:
    s = Settings(namespace="x", workers=0, chunk_size=256, api_token="t")
    back = Settings.model_validate_json(s.model_dump_json(exclude={"api_token"}))
    assert back.namespace == "x" and back.chunk_size == 256 and back.api_token is None


def test_zenoh_config_turns_multicast_scouting_off() -> None:
    conf = zenoh_config("router", listen=["tcp/127.0.0.1:7447"])
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("mode")) == "router"
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]


@pytest.mark.parametrize("mode, kwargs, match", [
    ("router", {}, "listen"), ("client", {}, "connect"), ("broker", {}, "mode"),
])
def test_zenoh_config_refuses_incomplete_setups(mode, kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        zenoh_config(mode, **kwargs)


def test_a_client_receives_what_a_router_session_puts() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    payload = bytes(range(256)) * 4096  # 1 MiB: published whole with congestion control BLOCK
    with open_session("router", listen=[endpoint]) as router, \
            open_session("client", connect=[endpoint]) as client:
        sub = client.declare_subscriber("railsweep/test/**")
        with client.liveliness().declare_token("railsweep/test/ready"), \
                router.liveliness().declare_subscriber("railsweep/test/ready",
                                                       history=True) as ready:
            ready.recv()
            put(router, "railsweep/test/data", payload)
            sample = sub.recv()
        assert sample.payload.to_bytes() == payload
        sub.undeclare()
