"""Zenoh plumbing shared by coordinator, workers and replay: config builder, sessions, publishing.

The coordinating process opens a *router* listening on `settings.listen` unless `settings.connect`
names endpoints, in which case it (like every worker) is a *client* of those. Multicast scouting is
always off: peers find each other only through explicit endpoints.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Iterable
from pathlib import Path

import zenoh

log = logging.getLogger(__name__)

_LOG_ONCE = threading.Lock()
_log_initialised = False


def _init_zenoh_log() -> None:
    global _log_initialised
    with _LOG_ONCE:
        if not _log_initialised:
            zenoh.init_log_from_env_or("error")
            _log_initialised = True


def zenoh_config(mode: str, *, listen: Iterable[str] = (), connect: Iterable[str] = (),
                 base: Path | None = None) -> zenoh.Config:
    """A zenoh config: `mode` is "router", "client" or "peer"; multicast scouting off.

    `base`: a zenoh json5 config file read first (TLS, usrpwd, access control, ...; see
    SECURITY.md); mode, scouting and endpoints are then set on top of it.
    """
    if mode not in ("router", "client", "peer"):
        raise ValueError(f"zenoh mode must be router, client or peer, got {mode!r}")
    listen, connect = list(listen), list(connect)
    if mode == "router" and not listen:
        raise ValueError("a zenoh router needs at least one listen endpoint")
    if mode == "client" and not connect:
        raise ValueError("a zenoh client needs at least one connect endpoint (tcp/HOST:7447)")
    if base is not None and not Path(base).is_file():
        raise ValueError(f"zenoh config file {str(base)!r} (RAILSWEEP_ZENOH_CONFIG) does not exist")
    conf = zenoh.Config() if base is None else zenoh.Config.from_file(str(base))
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    if mode == "router" and not connect and json.loads(conf.get_json("scouting/delay")) is None:
        # A router waits scouting/delay (500 ms by default) in zenoh.open for peers to scout;
        # with multicast off and no router to link to there is none: no wait (unless set).
        conf.insert_json5("scouting/delay", "0")
    return conf


def open_session(mode: str, *, listen: Iterable[str] = (), connect: Iterable[str] = (),
                 base: Path | None = None) -> zenoh.Session:
    """Open a zenoh session (close it, or use it in a `with` block); `base` as in zenoh_config."""
    _init_zenoh_log()
    conf = zenoh_config(mode, listen=listen, connect=connect, base=base)
    session = zenoh.open(conf)
    log.info("zenoh %s session %s open (listen=%s connect=%s)", mode, session.zid(),
             list(listen), list(connect))
    return session


def put(session: zenoh.Session, key: str, payload: bytes) -> None:
    """Publish reliably: block rather than drop when the transmit queue is full."""
    session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
