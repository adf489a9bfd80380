"""Assemble the railsweep FastAPI app: routers, problem+json handlers, auth and body cap."""

from __future__ import annotations

import gc
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import swagger_ui_bundle
from fastapi import Depends, FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from services.api import health, problems, stats, studies, workers
from services.api.deps import documented_bearer
from services.api.middleware import (
    BearerAuthMiddleware,
    BodyLimitMiddleware,
    SlashRedirectMiddleware,
    StreamLimitMiddleware,
)
from services.api.responses import FiniteJSONResponse
from services.coordinator.engine import Coordinator
from services.settings import Settings

API_PREFIX = "/v1"
DOCS_ASSETS = "/docs/assets"  # Swagger UI's files, served from the swagger-ui-bundle package


def install_docs(app: FastAPI) -> None:
    """`/docs`: Swagger UI from this server's own copy (no CDN: it works offline)."""
    app.mount(DOCS_ASSETS, StaticFiles(directory=swagger_ui_bundle.swagger_ui_path),
              name="docs-assets")

    @app.get("/docs", include_in_schema=False)
    def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json", title=f"{app.title} API",
            swagger_js_url=f"{DOCS_ASSETS}/swagger-ui-bundle.js",
            swagger_css_url=f"{DOCS_ASSETS}/swagger-ui.css",
            swagger_favicon_url=f"{DOCS_ASSETS}/favicon-32x32.png",
            swagger_ui_parameters={"validatorUrl": None})  # no call to validator.swagger.io


def create_app(settings: Settings, coordinator: Coordinator) -> FastAPI:
    """The HTTP API over a started ``coordinator``, which its owner stops (see services.api.server).

    The app only reaches the coordinator between lifespan startup and shutdown.
    """

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.coordinator = coordinator
        # What exists at startup (modules, the app, ~150k objects) is never garbage: freezing
        # it keeps the cyclic collector's full passes off it. Each such pass held the GIL for
        # 70-110 ms during big submissions, and so stalled /healthz on the event loop.
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            app.state.coordinator = None
            gc.unfreeze()

    app = FastAPI(
        title="railsweep",
        summary="Frequency sweeps of railway track with tuned rail dampers, on zenoh workers",
        version="0.1.0",
        lifespan=lifespan,
        generate_unique_id_function=lambda route: route.name,  # operationId = function name
        docs_url=None,  # served by install_docs from local files, not a CDN
        redoc_url=None,  # ReDoc has no packaged bundle: /docs only
        default_response_class=FiniteJSONResponse,
    )
    app.state.settings = settings
    app.state.coordinator = None
    problems.install(app)
    install_docs(app)
    token = settings.api_token.get_secret_value() if settings.api_token is not None else ""
    secured = [Depends(documented_bearer)] if token else []
    responses = {**problems.API_PROBLEMS, **(problems.AUTH_PROBLEMS if token else {})}
    app.include_router(health.router)
    for router in (studies.router, workers.router, stats.router):
        app.include_router(router, prefix=API_PREFIX, dependencies=secured, responses=responses)
    problems.document_problems(app)
    app.router.redirect_slashes = False  # its Location would carry the client's Host header
    app.add_middleware(SlashRedirectMiddleware, router=app.router)
    app.add_middleware(StreamLimitMiddleware, max_streams=settings.max_streams)
    # Added last = outermost: auth answers before the body cap reads anything.
    app.add_middleware(BodyLimitMiddleware, max_body_bytes=settings.max_body_bytes)
    if token:
        app.add_middleware(BearerAuthMiddleware, token=token)
    return app
