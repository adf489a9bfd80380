"""RAILSWEEP_ZENOH_CONFIG: a zenoh json5 file every session reads before railsweep's own keys."""

import pytest
from pydantic import ValidationError

from services.bus.sessions import open_session
from services.settings import Settings

from .conftest import free_port


def test_sessions_start_from_the_given_zenoh_config_file(tmp_path):
    conf = tmp_path / "zenoh.json5"
    # an observable key: the session id; mode and endpoints still come from railsweep
    conf.write_text('{ id: "a1b2c3d4e5f60718", mode: "peer" }\n')
    settings = Settings(zenoh_config=conf, listen=[f"tcp/127.0.0.1:{free_port()}"])
    with open_session("router", listen=settings.listen, base=settings.zenoh_config) as session:
        assert str(session.zid()) == "a1b2c3d4e5f60718"


def test_a_missing_zenoh_config_file_is_refused_at_start(tmp_path, monkeypatch):
    monkeypatch.setenv("RAILSWEEP_ZENOH_CONFIG", str(tmp_path / "absent.json5"))
    with pytest.raises(ValidationError, match="zenoh_config"):
        Settings()


def test_a_lone_router_does_not_wait_to_scout_peers_but_a_linked_or_configured_one_does(tmp_path):
    from services.bus.sessions import zenoh_config

    listen = ["tcp/127.0.0.1:7447"]
    # multicast off, nothing to link to: zenoh's default 500 ms scouting wait would be idle
    assert zenoh_config("router", listen=listen).get_json("scouting/delay") == "0"
    linked = zenoh_config("router", listen=listen, connect=["tcp/127.0.0.1:7448"])
    assert linked.get_json("scouting/delay") == "null"
    conf = tmp_path / "zenoh.json5"
    conf.write_text("{ scouting: { delay: 250 } }\n")
    assert zenoh_config("router", listen=listen, base=conf).get_json("scouting/delay") == "250"
    assert zenoh_config("client", connect=listen).get_json("scouting/delay") == "null"
