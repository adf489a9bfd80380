"""Helpers of the API and client tests (no tests here): a real service on loopback ports.

`live_service` starts the embedded zenoh router, the coordinator and real worker processes
(services.local), then uvicorn on an ephemeral 127.0.0.1 port, and stops all of it on exit.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import uvicorn
from fastapi import FastAPI

from services.api.main import create_app
from services.api.server import GRACEFUL_SHUTDOWN_S, listening_socket, uvicorn_config
from services.settings import Settings

log = logging.getLogger(__name__)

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


@contextmanager
def running(app: FastAPI, host: str = "127.0.0.1", port: int = 0, ready_timeout: float = 20.0,
            graceful_shutdown_s: int = GRACEFUL_SHUTDOWN_S) -> Iterator[str]:
    """Serve ``app`` with uvicorn in a thread; yields its base URL once /healthz answers.

    ``port=0`` takes an ephemeral port. On exit the server shuts down (lifespan included) and
    the thread is joined.
    """
    sock = listening_socket(host, port)
    base_url = f"http://{host}:{sock.getsockname()[1]}"
    server = uvicorn.Server(uvicorn_config(app, host, port, log_level="warning",
                                           graceful_shutdown_s=graceful_shutdown_s))
    failure: list[BaseException] = []

    def run() -> None:
        try:
            server.run(sockets=[sock])
        except (Exception, SystemExit) as exc:  # handed to the caller's thread below
            failure.append(exc)

    thread = threading.Thread(target=run, name=f"uvicorn {base_url}", daemon=True)
    thread.start()
    try:
        _wait_healthy(base_url, thread, ready_timeout)
        if failure:
            raise RuntimeError(f"uvicorn on {base_url} failed to start") from failure[0]
        yield base_url
    finally:
        server.should_exit = True
        thread.join(timeout=graceful_shutdown_s + 10)
        sock.close()
        if thread.is_alive():
            log.error("uvicorn on %s did not stop within %s s", base_url, graceful_shutdown_s + 10)


def _wait_healthy(base_url: str, thread: threading.Thread, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    with httpx.Client(base_url=base_url, timeout=1.0) as http:
        while time.monotonic() < deadline and thread.is_alive():
            try:
                if http.get("/healthz").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.02)  # nothing to await: the server is another thread binding a port
    raise TimeoutError(f"uvicorn on {base_url} not healthy within {timeout} s "
                       f"(thread {'alive' if thread.is_alive() else 'exited'})")
