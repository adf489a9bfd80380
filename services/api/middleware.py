"""ASGI middleware: bearer-token auth and a request-body size cap, both answering problem+json;
the trailing-slash redirect with a relative Location."""

from __future__ import annotations

import hmac
import re

from starlette.datastructures import Headers
from starlette.exceptions import HTTPException
from starlette.responses import Response
from starlette.routing import Match, Router
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from services.api.problems import problem_response

OPEN_PATHS = frozenset({"/healthz", "/readyz"})


class BodyTooLarge(HTTPException):
    """Raised from ``receive`` once more than the cap has arrived (413)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body is larger than the {limit}-byte limit")


def _content_length(scope: Scope) -> int | None:
    raw = Headers(scope=scope).get("content-length")
    try:
        return int(raw) if raw is not None else None
    except ValueError:
        return None


class BodyLimitMiddleware:
    """Refuse bodies over ``max_body_bytes``.

    A declared Content-Length over the cap is refused before a byte of body is read; a body
    without one (chunked) is counted as it streams and refused as soon as it passes the cap.
    """

    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        if max_body_bytes < 0:
            raise ValueError(f"max_body_bytes must be >= 0, got {max_body_bytes}")
        self.app = app
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.max_body_bytes
        declared = _content_length(scope)
        if declared is not None and declared > limit:
            too_large = BodyTooLarge(limit)
            response = problem_response(413, too_large.detail, instance=scope.get("path"),
                                        headers={"Connection": "close"})
            await response(scope, receive, send)
            return

        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge as exc:
            # Normally the app's HTTPException handler has already answered; this covers a
            # body read outside a route (e.g. by other middleware).
            if started:
                raise
            response = problem_response(413, exc.detail, instance=scope.get("path"),
                                        headers={"Connection": "close"})
            await response(scope, receive, send)


class BearerAuthMiddleware:
    """Require ``Authorization: Bearer <token>`` on every path except the health checks."""

    def __init__(self, app: ASGIApp, token: str, open_paths: frozenset[str] = OPEN_PATHS) -> None:
        if not token:
            raise ValueError("api token must be a non-empty string")
        self.app = app
        self._expected = token.encode()
        self.open_paths = open_paths

    def _authorized(self, scope: Scope) -> bool:
        header = Headers(scope=scope).get("authorization", "")
        scheme, _, credentials = header.partition(" ")
        # Headers are latin-1 decoded: re-encode to the raw bytes; compare_digest is constant-time.
        return scheme.lower() == "bearer" and hmac.compare_digest(
            credentials.strip().encode("latin-1"), self._expected
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["path"] in self.open_paths or self._authorized(scope):
            await self.app(scope, receive, send)
            return
        response = problem_response(
            401, "send Authorization: Bearer <token> (the server's RAILSWEEP_API_TOKEN)",
            type_="unauthorized", instance=scope.get("path"),
            headers={"WWW-Authenticate": 'Bearer realm="railsweep"'},
        )
        await response(scope, receive, send)


class SlashRedirectMiddleware:
    """307 from ``/path/`` to ``/path`` when only the latter is a route, with a relative
    Location (path and query only).

    Starlette's own redirect (``redirect_slashes``, turned off by create_app) builds an absolute
    URL from the Host header, so a client-chosen host ended up in Location.
    """

    def __init__(self, app: ASGIApp, router: Router) -> None:
        self.app = app
        self.router = router

    def _target(self, scope: Scope) -> str | None:
        if scope["type"] != "http":
            return None
        path: str = scope["path"]
        if path == "/" or not path.endswith("/"):
            return None
        stripped = {**scope, "path": path.rstrip("/")}
        if not any(route.matches(stripped)[0] is Match.FULL for route in self.router.routes):
            return None
        raw = scope.get("raw_path") or path.encode()
        location = "/" + raw.decode("latin-1").rstrip("/").lstrip("/")  # never //host
        query = scope.get("query_string", b"")
        return location + (f"?{query.decode('latin-1')}" if query else "")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        target = self._target(scope)
        if target is None:
            await self.app(scope, receive, send)
            return
        await Response(status_code=307, headers={"Location": target})(scope, receive, send)


EVENTS_PATH = re.compile(r"^/v1/studies/[^/]+/events$")


class StreamLimitMiddleware:
    """At most `max_streams` open event streams; beyond, 503 with Retry-After (problem+json).

    Counted for the whole life of the ASGI call, so a stream that ends in any way (the client
    goes, the study ends, shutdown) frees its place.
    """

    def __init__(self, app: ASGIApp, max_streams: int, retry_after_s: int = 5) -> None:
        self.app = app
        self.max_streams = max_streams
        self.retry_after_s = retry_after_s
        self.open = 0

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not EVENTS_PATH.match(scope["path"]):
            await self.app(scope, receive, send)
            return
        if self.open >= self.max_streams:
            response = problem_response(
                503, f"{self.open} event streams are open, the most this server allows; retry "
                "later (the stream resumes with Last-Event-ID)", instance=scope.get("path"),
                headers={"Retry-After": str(self.retry_after_s)})
            await response(scope, receive, send)
            return
        self.open += 1  # one event loop: no lock needed
        try:
            await self.app(scope, receive, send)
        finally:
            self.open -= 1
