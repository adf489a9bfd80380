"""Run the HTTP API: ``serve(settings)`` for `railsweep serve`, ``running(app)`` for tests."""

from __future__ import annotations

import logging
import resource
import signal
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import httpx
import uvicorn
from fastapi import FastAPI

from services.api.main import create_app
from services.api.protocol import bounded_protocol
from services.logs import limit_repeats
from services.settings import Settings

log = logging.getLogger(__name__)

# Open event streams would otherwise hold a shutdown forever (s).
GRACEFUL_SHUTDOWN_S = 5  # s


KEEP_ALIVE_S = 5  # an idle keep-alive connection is closed after this (s)
FD_RESERVE = 256  # file descriptors kept for archives, zenoh and workers beyond HTTP connections


def connection_limit(wanted: int) -> int:
    """`wanted` HTTP connections, fewer if the process's open-file limit (raised to its hard
    limit first) would not leave FD_RESERVE descriptors for everything else."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard == resource.RLIM_INFINITY or soft < hard:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
            soft = hard
        except (ValueError, OSError):
            pass
    if soft == resource.RLIM_INFINITY:
        return wanted
    return max(8, min(wanted, soft - FD_RESERVE))


def uvicorn_config(app: FastAPI, host: str, port: int, log_level: str = "info",
                   graceful_shutdown_s: int = GRACEFUL_SHUTDOWN_S,
                   settings: Settings | None = None) -> uvicorn.Config:
    """The uvicorn configuration railsweep runs with; open streams are cut after
    ``graceful_shutdown_s`` seconds of shutdown.

    Floods are bounded (see services.api.protocol): at most `settings.max_connections` open
    connections (requests beyond `limit_concurrency`, the same number, get 503), a request head
    must arrive within `settings.header_timeout` s, idle keep-alive connections close after
    KEEP_ALIVE_S; uvicorn's and asyncio's repeated log lines are rate-limited.
    """
    settings = settings or getattr(app.state, "settings", None) or Settings()
    connections = connection_limit(settings.max_connections)
    config = uvicorn.Config(app, host=host, port=port, log_level=log_level, lifespan="on",
                            timeout_graceful_shutdown=graceful_shutdown_s, access_log=True,
                            http=bounded_protocol(settings.header_timeout, connections),
                            limit_concurrency=connections, timeout_keep_alive=KEEP_ALIVE_S)
    limit_repeats("uvicorn.error", "uvicorn.access", "asyncio")
    return config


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

    # HTTP answers at once whatever the archive holds; its studies are read in the background
    with EmbeddedService(settings, background_restore=True) as coordinator:
        app = create_app(settings, coordinator)
        log.info("railsweep API on http://%s:%d (auth %s, %d local workers)", settings.host,
                 settings.port, "on" if settings.api_token else "off", settings.workers)
        _Server(uvicorn_config(app, settings.host, settings.port, settings=settings)).run()


def listening_socket(host: str, port: int) -> socket.socket:
    """A bound TCP socket for uvicorn.

    Made with proto IPPROTO_TCP: asyncio sets TCP_NODELAY on accepted connections only then, and
    without it every keep-alive response waits ~40 ms for the client's delayed ACK (Nagle).
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    return sock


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
