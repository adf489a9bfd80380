"""Stats resource: the coordinator's counters of what it did and dropped, and its gauges."""

from __future__ import annotations

from fastapi import APIRouter

from services.api.deps import CoordinatorDep

router = APIRouter(prefix="/stats", tags=["stats"])


@router.get("", response_model=dict[str, int])
def get_stats(coord: CoordinatorDep) -> dict[str, int]:
    """Counters since start (tasks sent, results accepted, and every kind of result or query
    dropped: malformed, foreign, unleased, mismatched, late, duplicate; chunks requeued), plus
    the gauges queries_held, chunks_pending and chunks_leased. Dropped items are logged too, at
    most a few lines per kind every 10 s (services.logs)."""
    return coord.stats()
