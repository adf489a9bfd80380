"""FastAPI dependencies: the app's settings and coordinator, study ids, and the bearer scheme."""

from __future__ import annotations

import re
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from services.coordinator import Coordinator, StudyNotFound
from services.settings import Settings

# Server-generated study ids: anything else is unknown (404) and never reaches the filesystem.
STUDY_ID_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")

# Enforcement lives in BearerAuthMiddleware (it also covers /docs and unknown paths); this scheme
# only documents the requirement in the OpenAPI document.
bearer_scheme = HTTPBearer(
    auto_error=False, description="RAILSWEEP_API_TOKEN, when the server sets one"
)


def get_settings(request: Request) -> Settings:
    """The settings the app was built with."""
    settings: Settings = request.app.state.settings
    return settings


def get_coordinator(request: Request) -> Coordinator:
    """The running coordinator; 503 while the app is starting or stopping."""
    coordinator: Coordinator | None = getattr(request.app.state, "coordinator", None)
    if coordinator is None:
        raise HTTPException(503, "the coordinator is not running", headers={"Retry-After": "1"})
    return coordinator


def documented_bearer(
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
) -> None:
    """No-op at run time (the middleware already checked); adds the security scheme to OpenAPI."""


def study_id(
    study_id: Annotated[str, Path(description="server-generated study id")],
) -> str:
    """A syntactically valid study id, else 404 (StudyNotFound)."""
    if STUDY_ID_PATTERN.fullmatch(study_id) is None:
        raise StudyNotFound(study_id)
    return study_id


SettingsDep = Annotated[Settings, Depends(get_settings)]
CoordinatorDep = Annotated[Coordinator, Depends(get_coordinator)]
StudyId = Annotated[str, Depends(study_id)]
