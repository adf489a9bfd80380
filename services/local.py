"""The zero-configuration deployment: coordinator with its in-process router plus local workers.

`EmbeddedService(settings)` is a Coordinator that, once started, also spawns `settings.workers`
local worker processes connected to it (`LocalWorkers`), and stops them before itself. Worker
processes use the `spawn` start method (forking after zenoh.open hangs) and stop on SIGTERM or
when this process exits or dies (they watch a pipe whose other end only this process holds).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess

from services.coordinator.engine import Coordinator
from services.settings import Settings
from services.worker import process_main

log = logging.getLogger(__name__)

STOP_TIMEOUT_S = 10.0  # a worker finishing its chunk gets this long after SIGTERM


class LocalWorkers:
    """Worker processes on this machine; `with LocalWorkers(settings, 2):` or start()/stop()."""

    def __init__(self, settings: Settings, count: int | None = None, *, burst: bool = False,
                 env: dict[str, str] | None = None) -> None:
        self.settings = settings
        self.count = settings.workers if count is None else count
        if self.count < 0:
            raise ValueError(f"worker count must be >= 0, got {self.count}")
        self.burst = burst
        self.env = dict(env or {})
        self.processes: list[BaseProcess] = []
        self._pipes: list[Connection] = []
        self._ctx = mp.get_context("spawn")
        self._settings_json = settings.model_dump_json(exclude={"api_token"})

    def __enter__(self) -> LocalWorkers:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Spawn `count` workers (returns at once: they connect and announce themselves)."""
        for _ in range(self.count):
            self.add()

    def add(self, env: dict[str, str] | None = None) -> BaseProcess:
        """Spawn one more worker process (e.g. mid-study); returns it."""
        reader, writer = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(
            target=process_main, name=f"railsweep-worker-{len(self.processes)}",
            args=(self._settings_json,),
            kwargs={"burst": self.burst, "parent_conn": reader,
                    "log_level": logging.getLogger().getEffectiveLevel(),
                    "env": {**self.env, **(env or {})}},
            daemon=True)
        proc.start()
        reader.close()  # only the child holds the reading end: EOF there means we are gone
        self.processes.append(proc)
        self._pipes.append(writer)
        log.info("local worker process %s started (pid %s)", proc.name, proc.pid)
        return proc

    @property
    def alive(self) -> list[BaseProcess]:
        return [p for p in self.processes if p.is_alive()]

    def signal_stop(self) -> None:
        """Tell every worker to stop (pipe closed, SIGTERM): each exits after its current chunk."""
        for pipe in self._pipes:
            pipe.close()
        for proc in self.processes:
            if proc.is_alive():
                proc.terminate()

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> None:
        """Ask every worker to stop, wait up to `timeout` s, then kill what is left."""
        self.signal_stop()
        for proc in self.processes:
            proc.join(timeout)
            if proc.is_alive():
                log.warning("worker %s (pid %s) did not stop in %.0f s: killed", proc.name,
                            proc.pid, timeout)
                proc.kill()
                proc.join(5.0)
        self.processes.clear()
        self._pipes.clear()


class EmbeddedService(Coordinator):
    """Coordinator (router in-process unless `connect` is set) plus `settings.workers` workers."""

    def __init__(self, settings: Settings, *, background_restore: bool = False) -> None:
        super().__init__(settings, background_restore=background_restore)
        self.local = LocalWorkers(settings)

    def start(self) -> None:
        # Workers first: their interpreter start, imports and solver warm-up (seconds) overlap
        # the router's and coordinator's start; they connect once warm, and retry until then.
        self.local.start()
        try:
            super().start()
        except BaseException:
            self.local.stop()
            raise

    def stop(self) -> None:
        self.local.signal_stop()
        self.drain()  # release the workers' held queries so they see the signal at once
        self.local.stop()
        super().stop()
