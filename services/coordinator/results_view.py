"""The coordinator's results: a study's document while it runs, and a finished study's read
back from its archive a batch of variants at a time (`StreamedResults`), so that serving the
results of a big study does not hold all of its arrays, nor its whole JSON document.

`ResultsView` is the part of the Registry that answers for results; it reads the registry's
studies under its lock and never changes them.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from schemas.results import RESULTS_VERSION, build_variant_result, study_head
from schemas.sweep import content_hashes, frequency_count_at
from schemas.variant import Variant
from services.archive.reader import ArchiveError, archive_path, read_indexed
from services.archive.seek import ChunkSeeker
from services.coordinator import design as coordination
from services.coordinator.held import ArchiveCache, unreadable
from services.coordinator.study import Study, results_document, results_inputs
from services.results.stream import BATCH_POINTS


@dataclass
class StreamedResults:
    """A results document made a variant at a time: `docs()` yields the variant documents in
    order (each call anew); `study` is the document's study object without `complete`. A
    document built whole (a study in flight, a design study) is `built`, as it is."""

    study_id: str
    study: dict[str, Any]
    #: False when variants were left out (so the document is not complete, whatever they are)
    whole: bool
    docs: Callable[[], Iterator[dict[str, Any]]]
    #: variant documents without values, one per shape of variant (for a table's header)
    skeletons: Callable[[], list[dict[str, Any]]]
    version: int = RESULTS_VERSION
    built: dict[str, Any] | None = None

    def document(self) -> dict[str, Any]:
        """The whole results document (as `Registry.results` gives it)."""
        if self.built is not None:
            return self.built
        docs = list(self.docs())
        complete = self.whole and all(d["complete"] for d in docs)
        return {"version": self.version, "study": {**self.study, "complete": complete},
                "variants": docs}


def _batches(indices: Sequence[int], count: Callable[[int], int]) -> Iterator[list[int]]:
    """`indices` in runs of at most BATCH_POINTS frequencies (`count(i)` of variant i; a run
    holds one variant at least)."""
    batch: list[int] = []
    points = 0
    for i in indices:
        n = count(i)
        if batch and points + n > BATCH_POINTS:
            yield batch
            batch, points = [], 0
        batch.append(i)
        points += n
    if batch:
        yield batch


def finished_results(study: Study, path: Path, computed_only: bool) -> StreamedResults | None:
    """A finished study's results, read from its archive at `path` a batch at a time; None if
    the archive has no /index (format 1, or finished by an older writer): read it whole.
    `computed_only` leaves out the variants with no computed frequency."""
    try:
        index = read_indexed(path)
        if index is not None:
            ChunkSeeker(path).close()  # its summary reads: the failures worth saying now
    except (ArchiveError, OSError) as exc:
        raise unreadable(study.id, path, exc) from exc
    if index is None:
        return None
    accepted = set(study.results)
    times = {cid: c.log_time_ns for cid, c in index.chunks.items() if cid in accepted}
    by_hash: dict[str, list[str]] = {}  # a variant's accepted chunks, in archive order
    for cid in sorted(times, key=times.__getitem__):
        by_hash.setdefault(study.plan[cid].variant_id, []).append(cid)
    variants, request, modes = study.variants, study.request, study.modes
    hashes = content_hashes(variants)
    chosen = [i for i in range(len(variants)) if not computed_only or hashes[i] in by_hash]

    def docs() -> Iterator[dict[str, Any]]:
        with ChunkSeeker(path) as seeker:
            for batch in _batches(chosen, lambda i: frequency_count_at(variants, i)):
                wanted = {cid: times[cid] for i in batch for cid in by_hash.get(hashes[i], ())}
                try:
                    arrays = {c.chunk_id: c.arrays for c in seeker.chunks(wanted)}
                except (ArchiveError, OSError) as exc:
                    raise unreadable(study.id, path, exc) from exc
                for i in batch:
                    yield build_variant_result(
                        variants[i], [arrays[c] for c in by_hash.get(hashes[i], ())], modes,
                        request.noise)

    def skeletons() -> list[dict[str, Any]]:
        shapes: dict[tuple[Any, ...], Variant] = {}
        for i in chosen:
            v = variants[i]
            shapes.setdefault((v.outputs.model_dump_json(), v.parameters.absorber is None,
                               v.frequency_count), v)
        return [build_variant_result(v, None, modes, request.noise) for v in shapes.values()]

    return StreamedResults(study.id, _study_object(study), len(chosen) == len(variants),
                           docs, skeletons)


def _study_object(study: Study) -> dict[str, Any]:
    head = study_head(study.request, study.id, study.status, False)
    del head["complete"]
    return head


def whole(document: dict[str, Any]) -> StreamedResults:
    """A document built whole, as StreamedResults (a study in flight, a design study)."""
    study = {k: v for k, v in (document.get("study") or {}).items() if k != "complete"}
    docs = list(document.get("variants", []))
    return StreamedResults(str(study.get("id") or ""), study, True, lambda: iter(docs),
                           lambda: docs, int(document.get("version", RESULTS_VERSION)),
                           built=document)


class ResultsView:
    """Results of the registry's studies (mixed into services.coordinator.registry.Registry)."""

    _lock: threading.RLock
    _archives: ArchiveCache
    settings: Any
    _study: Callable[[str], Study]

    def results(self, study_id: str) -> dict[str, Any]:
        """The results document (partial while the study runs)."""
        return self.results_stream(study_id).document()

    def results_stream(self, study_id: str, computed_only: bool = False) -> StreamedResults:
        """The results, a variant document at a time for a finished study (its arrays read
        back from the archive a batch at a time), else the document built now. `computed_only`
        leaves out the variants of a finished study that have no computed frequency."""
        with self._lock:
            study = self._study(study_id)
            if study.design is not None and not study.released:
                return whole(coordination.results(study))
            if not study.released:
                inputs = results_inputs(study)
                dropped = study.held_chunks() < study.chunks_done
        if study.design is not None:
            return whole(coordination.results(study, self._archived_arrays(study_id)))
        if not study.released:
            if dropped:  # some arrays are only on disk now
                live = self._live_arrays(study_id)
                with self._lock:
                    inputs = results_inputs(study, live)
            return whole(results_document(inputs))
        streamed = finished_results(study, archive_path(self.settings.archive, study.id),
                                    computed_only)
        if streamed is None:  # an archive without /index: its chunks are read whole
            from services.archive.results import document_from_chunks

            chunks = [c for c in self._archived_study(study_id).chunks.values()
                      if c.chunk_id in study.results]
            chunks.sort(key=lambda c: c.log_time_ns)
            return whole(document_from_chunks(study.request, study.variants, chunks,
                                              study_id=study.id, status=study.status,
                                              modes=study.modes))
        return streamed

    def _live_arrays(self, study_id: str) -> dict[str, dict[str, np.ndarray]]:
        """Chunk id -> arrays of every accepted chunk of a study in flight: those held in memory,
        the others read back from its (unfinished, flushed) archive."""
        with self._lock:
            study = self._study(study_id)
            held = {cid: a for cid, a in study.results.items() if a is not None}
            accepted = set(study.results)
        archived = self._archives.in_flight(study_id)
        out = {cid: c.arrays for cid, c in archived.chunks.items() if cid in accepted}
        out.update(held)
        return out

    def _archived_arrays(self, study_id: str, chunk_ids: Iterable[str] | None = None
                         ) -> dict[str, dict[str, np.ndarray]]:
        """Chunk id -> arrays of a finished study, read from its archive: of `chunk_ids` only
        (found through its /index and read alone) when given and the archive has an index,
        else of every chunk."""
        if chunk_ids is not None:
            path = archive_path(self.settings.archive, study_id)
            try:
                index = read_indexed(path)
                if index is not None:
                    wanted = {cid: index.chunks[cid].log_time_ns for cid in set(chunk_ids)
                              if cid in index.chunks}
                    with ChunkSeeker(path) as seeker:
                        return {c.chunk_id: c.arrays for c in seeker.chunks(wanted)}
            except (ArchiveError, OSError) as exc:
                raise unreadable(study_id, path, exc) from exc
        return {cid: chunk.arrays for cid, chunk in self._archived_study(study_id).chunks.items()}

    def _archived_study(self, study_id: str) -> Any:
        """A finished study's archive, read back (the last few read are kept: ArchiveCache)."""
        return self._archives.finished(study_id)
