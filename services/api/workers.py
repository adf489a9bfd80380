"""Workers resource: the workers the coordinator knows (alive or lost) and what each holds."""

from __future__ import annotations

from fastapi import APIRouter

from schemas.status import WorkerInfo
from services.api.deps import CoordinatorDep
from services.api.models import Page

router = APIRouter(prefix="/workers", tags=["workers"])


@router.get("", response_model=Page[WorkerInfo])
def list_workers(coord: CoordinatorDep) -> Page[WorkerInfo]:
    """Known workers, alive ones first (``alive`` false once the liveliness token is gone),
    with the chunks each one holds."""
    workers = coord.workers()
    return Page[WorkerInfo](data=workers, count=len(workers))
