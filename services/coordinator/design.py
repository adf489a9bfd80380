"""A design study on the coordinator's ordinary chunk path: the loop's variants become planned
chunks of the study, and its finished variants feed the loop.

The coordinator calls, under its lock:
- `start(study, chunk_size)` when a design study is submitted: plans the first variants;
- `on_chunk(study, chunk)` after accepting a chunk: once every chunk of the chunk's variant is in,
  the loop turns the arrays into trial records and plans the next batch;
- `restore(study, archived, chunk_size)` when rebuilding a study from its archive: replays the
  archived trials into the loop (nothing recomputed) and plans exactly what the loop still needs;
- `results(study, chunk_arrays)` for the results document.
Each returns the chunks newly planned (to queue) and the trial records to archive and stream.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from schemas.variant import Variant
from services.coordinator.planning import ChunkPlan, chunk_id_for
from services.design.loop import DesignLoop
from services.design.results import design_results_document, reported_indices
from services.design.trials import TrialRecord

ChunkArrays = Mapping[str, Mapping[str, np.ndarray]]
# `study` below is a services.coordinator.study.Study, which calls `restore` and `trial_event`
# while rebuilding a study from its archive: this module does not import it back.
Study = Any


@dataclass
class DesignState:
    """What the coordinator keeps of a design study besides its ordinary Study state."""

    loop: DesignLoop
    chunk_size: int
    positions: dict[str, int] = field(default_factory=dict)  # content hash -> study.variants pos
    streamed: list[TrialRecord] = field(default_factory=list)  # trials with an event, in order


def is_design(request: Any) -> bool:
    return getattr(request, "optimize", None) is not None or \
        getattr(request, "calibrate", None) is not None


def work(request: Any) -> int:
    """Frequencies a design study solves at most: every trial, and the bare track if needed."""
    from schemas.design_study import needs_bare

    spec = request.optimize or request.calibrate
    return (spec.trials + int(needs_bare(request))) * request.frequencies.count


def _chunks_of(variant: Variant, position: int, chunk_size: int) -> list[ChunkPlan]:
    f = variant.frequency_hz
    return [ChunkPlan(chunk_id_for(variant.content_hash, f[s:min(s + chunk_size, f.size)]),
                      variant.content_hash, (position,), s, min(s + chunk_size, int(f.size)))
            for s in range(0, int(f.size), chunk_size)]


def _add_variant(study: Study, state: DesignState, variant: Variant) -> list[ChunkPlan]:
    """Add `variant` to the study (once per content hash); its chunks not planned before."""
    if variant.content_hash in state.positions:
        return []
    position = len(study.variants)
    study.variants.append(variant)
    state.positions[variant.content_hash] = position
    new = [c for c in _chunks_of(variant, position, state.chunk_size) if c.chunk_id not in
           study.plan]
    for chunk in new:
        study.plan[chunk.chunk_id] = chunk
    return new


def _arrays(study: Study, content_hash: str, source: ChunkArrays) -> dict[str, np.ndarray] | None:
    """A variant's arrays joined from its chunks, or None while one is missing."""
    chunks = sorted((c for c in study.plan.values() if c.variant_id == content_hash),
                    key=lambda c: c.start)
    parts = [source.get(c.chunk_id) for c in chunks]
    if not parts or any(p is None for p in parts):
        return None
    out: dict[str, np.ndarray] = {}
    first = parts[0]
    assert first is not None
    for name in first:
        out[name] = first[name] if name in ("z_force", "transfer_z") else np.concatenate(
            [p[name] for p in parts if p is not None], axis=0)
    return out


def _advance(study: Study, state: DesignState,
             source: ChunkArrays) -> tuple[list[ChunkPlan], list[TrialRecord]]:
    """Feed every pending variant whose chunks are all in to the loop; plan the rest."""
    planned: list[ChunkPlan] = []
    loop = state.loop
    while not loop.done:
        progressed = False
        for variant in loop.pending():
            planned += _add_variant(study, state, variant)
            arrays = _arrays(study, variant.content_hash, source)
            if arrays is not None:
                loop.solved(variant, arrays)
                progressed = True
        if not progressed:
            break
    return planned, loop.take_records()


def start(study: Study, chunk_size: int) -> list[ChunkPlan]:
    """Attach a DesignLoop to a new design study and plan its first variants."""
    state = DesignState(DesignLoop(study.request), chunk_size)
    study.design = state
    study.variants.clear()
    study.plan.clear()
    planned, records = _advance(study, state, {})
    assert not records or all(r.state == "failed" for r in records)
    state.loop.new_records = records  # invalid first designs: archived by the coordinator
    return planned


def on_chunk(study: Study, chunk: ChunkPlan) -> tuple[list[ChunkPlan], list[TrialRecord]]:
    """After `chunk` was accepted: new chunks to queue and finished trial records."""
    state: DesignState = study.design
    source = {cid: a for cid, a in study.results.items() if a is not None}
    return _advance(study, state, source)


def pending_records(study: Study) -> list[TrialRecord]:
    """Trial records made outside `on_chunk` (at start or restore) not yet archived."""
    state: DesignState = study.design
    return state.loop.take_records()


def done(study: Study) -> bool:
    state: DesignState | None = study.design
    return state is not None and state.loop.done


def restore(study: Study, trials: list[dict[str, Any]], archived_chunks: ChunkArrays,
            chunk_size: int) -> None:
    """Rebuild a design study's loop from its archived trials and plan what it needs: every told
    trial's variant (for the results) and the open batch; feed the loop what the archive holds."""
    records = [TrialRecord.from_json(t) for t in sorted(trials, key=lambda t: t["number"])]
    state = DesignState(DesignLoop(study.request, records), chunk_size)
    study.design = state
    study.variants.clear()
    study.plan.clear()
    loop = state.loop
    if loop.bare is not None:
        _add_variant(study, state, loop.bare)
    for record in records:
        if record.error is None or not record.error.startswith("invalid design"):
            _add_variant(study, state, loop.variant(record.number))
    # trials whose chunks were all archived before a crash, but not their records: told now
    _, loop.new_records = _advance(study, state, archived_chunks)


def results(study: Study, chunk_arrays: ChunkArrays | None = None) -> dict[str, Any]:
    """The design study's results document (partial while it runs)."""
    state: DesignState = study.design
    source = chunk_arrays if chunk_arrays is not None else \
        {cid: a for cid, a in study.results.items() if a is not None}
    arrays: dict[int, Any] = {}
    for index in reported_indices(state.loop):
        number = state.loop.trial_of(index)
        variant = state.loop.bare if number is None else state.loop.variant(number)
        assert variant is not None
        chunks = [source[c.chunk_id] for c in sorted(study.plan.values(), key=lambda c: c.start)
                  if c.variant_id == variant.content_hash and source.get(c.chunk_id) is not None]
        arrays[index] = chunks
    return design_results_document(state.loop, arrays, study_id=study.id, status=study.status)


def trial_event(study: Study, record: TrialRecord) -> dict[str, Any]:
    """Data of the SSE "trial" event: the trial and the best as of that trial (so an event
    rebuilt from the archive after a restart carries what was first sent)."""
    state: DesignState = study.design
    spec = study.request.optimize or study.request.calibrate
    state.streamed.append(record)  # in the order the events go out (= the archive's order)
    return {"trial": record.to_json(), **state.loop.best_so_far(state.streamed),
            "trials": spec.trials}
