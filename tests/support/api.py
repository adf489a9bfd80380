"""Helpers of the API and client tests (no tests here): a real service on loopback ports.

`live_service` starts the embedded zenoh router, the coordinator and real worker processes
(services.local), then uvicorn on an ephemeral 127.0.0.1 port, and stops all of it on exit.
"""

from __future__ import annotations

import socket
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from services.api.main import create_app
from services.api.server import running
from services.settings import Settings

PROBLEM_JSON = "application/problem+json"


def free_port() -> int:
    """A loopback TCP port that was free a moment ago (for the zenoh router's listen endpoint)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def service_settings(archive: Path, **overrides: Any) -> Settings:
    """Settings of an isolated test service: own router port, namespace and archive directory."""
    values: dict[str, Any] = {
        "listen": [f"tcp/127.0.0.1:{free_port()}"],
        "connect": [],
        "namespace": f"t{uuid.uuid4().hex[:12]}",
        "archive": archive,
        "workers": 1,
        "chunk_size": 16,
        "host": "127.0.0.1",
        "port": 0,
        "api_token": None,
    }
    values.update(overrides)
    return Settings(**values)


@dataclass(frozen=True)
class LiveService:
    """A running service: its base URL, coordinator and settings."""

    url: str
    coordinator: Any
    settings: Settings


@contextmanager
def live_service(settings: Settings) -> Iterator[LiveService]:
    """Router, coordinator, ``settings.workers`` worker processes and uvicorn; stopped on exit."""
    from services.local import EmbeddedService

    with EmbeddedService(settings) as coordinator:
        with running(create_app(settings, coordinator)) as url:
            yield LiveService(url, coordinator, settings)


def small_study(name: str = "api-test", count: int = 40, **extra: Any) -> dict[str, Any]:
    """A quick study document: bare track, two pad stiffnesses, ``count`` log-spaced frequencies."""
    doc: dict[str, Any] = {
        "name": name,
        "absorber": None,
        "excitation": {"z": 0.3},
        "frequencies": {"start": 50, "stop": 3000, "count": count, "spacing": "log"},
        "outputs": {"transfer_z": [0.6]},
        "sweep": {"pad.stiffness": [2.0e8, 3.5e8]},
    }
    doc.update(extra)
    return doc
