"""Run the HTTP API under uvicorn: ``serve(settings)`` for `railsweep serve`."""

from __future__ import annotations

import logging
import signal
from collections.abc import Iterator
from contextlib import contextmanager

import uvicorn
from fastapi import FastAPI

from services.api.main import create_app
from services.settings import Settings

log = logging.getLogger(__name__)

# Open event streams would otherwise hold a shutdown forever (s).
GRACEFUL_SHUTDOWN_S = 5  # s


def uvicorn_config(app: FastAPI, host: str, port: int, log_level: str = "info",
                   graceful_shutdown_s: int = GRACEFUL_SHUTDOWN_S) -> uvicorn.Config:
    """The uvicorn configuration railsweep runs with; open streams are cut after
    ``graceful_shutdown_s`` seconds of shutdown."""
    return uvicorn.Config(app, host=host, port=port, log_level=log_level, lifespan="on",
                          timeout_graceful_shutdown=graceful_shutdown_s, access_log=True)


class _Server(uvicorn.Server):
    """uvicorn.Server that returns after a signal-driven graceful shutdown.

    uvicorn re-raises the SIGINT/SIGTERM it handled once it has shut down, which would kill the
    process (SIGTERM) or raise KeyboardInterrupt before the coordinator and workers are stopped;
    returning lets the caller's ``with`` blocks close them in order.
    """

    @contextmanager
    def capture_signals(self) -> Iterator[None]:
        with super().capture_signals():
            yield
            if self._captured_signals:
                log.info("stopping on signal %s", ", ".join(
                    signal.Signals(s).name for s in self._captured_signals))
                self._captured_signals.clear()


def serve(settings: Settings) -> None:
    """Start router, coordinator and local workers, then serve the API until SIGINT/SIGTERM."""
    from services.local import EmbeddedService

    with EmbeddedService(settings) as coordinator:
        app = create_app(settings, coordinator)
        log.info("railsweep API on http://%s:%d (auth %s, %d local workers)", settings.host,
                 settings.port, "on" if settings.api_token else "off", settings.workers)
        _Server(uvicorn_config(app, settings.host, settings.port)).run()
