"""Workers resource: the live workers the coordinator sees and what each holds."""

from __future__ import annotations

from fastapi import APIRouter

from schemas.status import WorkerInfo
from services.api.deps import CoordinatorDep
from services.api.models import Page

router = APIRouter(prefix="/workers", tags=["workers"])


@router.get("", response_model=Page[WorkerInfo])
def list_workers(coord: CoordinatorDep) -> Page[WorkerInfo]:
    """Workers with a live liveliness token, with the chunks each one holds."""
    workers = coord.workers()
    return Page[WorkerInfo](data=workers, count=len(workers))
