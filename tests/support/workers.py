"""Real workers in threads of this process (faster to start than processes)."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from services.settings import Settings
from services.worker import Worker


class WorkerThreads:
    """Start workers in daemon threads; `stop` stops them all and joins their threads."""

    def __init__(self) -> None:
        self.running: list[tuple[Worker, threading.Thread]] = []

    def start(self, settings: Settings, **kwargs: Any) -> Worker:
        worker = Worker(settings, **kwargs)
        thread = threading.Thread(target=worker.run, name=f"worker {worker.worker_id}",
                                  daemon=True)
        thread.start()
        self.running.append((worker, thread))
        return worker

    def stop(self, timeout: float) -> list[threading.Thread]:
        """Stop every worker, join each thread up to `timeout` s; returns those still alive."""
        for worker, _ in self.running:
            worker.stop()
        for _, thread in self.running:
            thread.join(timeout=timeout)
        return [thread for _, thread in self.running if thread.is_alive()]


@contextmanager
def worker_threads(settings: Settings, count: int, **kwargs: Any) -> Iterator[list[Worker]]:
    """`count` workers in threads for the block; stopped and joined (30 s) on leaving it."""
    group = WorkerThreads()
    try:
        yield [group.start(settings, **kwargs) for _ in range(count)]
    finally:
        group.stop(30.0)
