"""uvicorn's h11 protocol with two bounds a connection flood needs (uvicorn has neither).

- Incomplete requests: a connection that has not completed a request's head within
  `header_timeout_s` of opening (or of its last response) is closed. uvicorn's keep-alive timer
  stops at the first byte, so a client that sends part of a header and then waits held its
  connection (and a file descriptor) forever.
- Open connections: beyond `max_connections` a new connection is closed at once, before it costs
  more than its accept. uvicorn's `limit_concurrency` answers 503 only once a request has arrived,
  and counts idle connections too.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from uvicorn.protocols.http.h11_impl import H11Protocol

from services.logs import limit_repeats

log = logging.getLogger(__name__)
limit_repeats(log)


class BoundedH11Protocol(H11Protocol):
    """H11Protocol closing slow-header and surplus connections (see the module docstring)."""

    header_timeout_s: float = 10.0
    max_connections: int = 1000

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._head_timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        if len(self.connections) > self.max_connections:
            log.warning("%d connections open, more than %d: new connections are closed",
                        len(self.connections), self.max_connections)
            transport.abort()
            return
        self._arm(None)

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def on_response_complete(self) -> None:
        cycle = self.cycle
        super().on_response_complete()
        if not self.transport.is_closing() and self.cycle is cycle:
            self._arm(cycle)

    def _arm(self, cycle: Any) -> None:
        self._disarm()
        self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_timeout, cycle)

    def _disarm(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timeout(self, cycle: Any) -> None:
        self._head_timer = None
        if self.cycle is cycle and not self.transport.is_closing():  # no request began since
            log.info("closed a connection that sent no complete request in %.0f s",
                     self.header_timeout_s)
            self.transport.abort()


def bounded_protocol(header_timeout_s: float, max_connections: int) -> type[BoundedH11Protocol]:
    """A BoundedH11Protocol class with these bounds (uvicorn instantiates it per connection)."""
    return type("BoundedH11Protocol", (BoundedH11Protocol,),
                {"header_timeout_s": header_timeout_s, "max_connections": max_connections})
