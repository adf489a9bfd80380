"""Fixtures for the bus, coordinator and worker tests: real zenoh on loopback, ephemeral ports."""

from __future__ import annotations

import socket
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from services.coordinator.engine import Coordinator
from services.local import LocalWorkers
from services.settings import Settings
from services.worker import Worker
from tests.support.workers import WorkerThreads


def free_port() -> int:
    """An ephemeral TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def bus_settings(tmp_path: Path) -> Callable[..., Settings]:
    """Settings for one test: a fresh loopback port, namespace and archive dir; no local workers."""
    port = free_port()
    namespace = f"t{uuid.uuid4().hex[:12]}"

    def make(**overrides: Any) -> Settings:
        values: dict[str, Any] = {
            "listen": [f"tcp/127.0.0.1:{port}"], "connect": [], "namespace": namespace,
            "workers": 0, "chunk_size": 64, "archive": tmp_path / "archive",
            "lease_seconds": 60.0, "max_retries": 2,
        }
        values.update(overrides)
        return Settings(**values)

    return make


@pytest.fixture
def start_coordinator() -> Iterator[Callable[[Settings], Coordinator]]:
    """Start coordinators (each with its in-process router); all are stopped at teardown."""
    started: list[Coordinator] = []

    def start(settings: Settings) -> Coordinator:
        coord = Coordinator(settings)
        coord.start()
        started.append(coord)
        return coord

    yield start
    for coord in reversed(started):
        coord.stop()


@pytest.fixture
def spawn_workers() -> Iterator[Callable[..., LocalWorkers]]:
    """Start local worker processes (spawned); all are stopped at teardown."""
    groups: list[LocalWorkers] = []

    def spawn(settings: Settings, count: int, env: dict[str, str] | None = None) -> LocalWorkers:
        group = LocalWorkers(settings, count, env=env)
        group.start()
        groups.append(group)
        return group

    yield spawn
    for group in groups:
        group.stop()


@pytest.fixture
def thread_workers() -> Iterator[Callable[..., Worker]]:
    """Run real workers in threads of this process (faster to start than processes)."""
    group = WorkerThreads()
    yield group.start
    assert not group.stop(15.0), "a worker thread did not stop"


def alive_workers(coord: Coordinator) -> set[str]:
    return {w.id for w in coord.workers() if w.alive}
