"""Study state the coordinator reports to the API: StudyStatus, StudyEvent and WorkerInfo."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, Field

StudyState = Literal["queued", "running", "done", "failed", "cancelled"]
FINAL_STATES: frozenset[str] = frozenset({"done", "failed", "cancelled"})
EventKind = Literal["progress", "chunk", "status", "trial"]


class StudyStatus(BaseModel):
    """Where a study stands: its state, progress and (if failed) the error."""

    id: str
    name: str | None = None
    tags: list[str] = Field(default_factory=list)
    status: StudyState
    chunks_done: int = Field(ge=0)
    chunks_total: int = Field(ge=0)
    eta_seconds: float | None = Field(None, description="estimated seconds to completion")
    error: str | None = None
    created: datetime
    updated: datetime

    @property
    def final(self) -> bool:
        return self.status in FINAL_STATES


class StudyEvent(BaseModel):
    """One event of a study's stream, ids 1..n per study (the SSE id)."""

    id: int = Field(ge=1)
    kind: EventKind
    data: dict[str, Any]


class WorkerInfo(BaseModel):
    """A worker the coordinator knows: alive by its liveliness token, and what it holds."""

    id: str
    alive: bool
    chunks_held: list[str] = Field(default_factory=list)
    chunks_done: int = Field(0, ge=0)
    results_rejected: int = Field(0, ge=0, description="results refused as not fitting their "
                                  "task (logged with the reason; the chunk was retried)")
    first_seen: datetime | None = None
    last_seen: datetime | None = None
