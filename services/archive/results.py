"""The one way from archived chunks to a results document (replay, and the coordinator once a
study's arrays live only in its finished archive)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from schemas.base import ACCEPTED_MAX_WORK
from schemas.results import ModesCache, build_results_document
from schemas.status import StudyState
from schemas.study import StudyRequest
from schemas.sweep import content_hashes
from schemas.variant import Variant
from services.archive.reader import (
    ArchivedChunk,
    ArchivedStudy,
    ArchiveError,
    iter_chunks_in_time_order,
    read_archive,
)


def archived_variants(study: ArchivedStudy, request: StudyRequest) -> Sequence[Variant]:
    """The archived study's variants: its variant documents (formats 1 and 2, and every study
    that is not a sweep), else its `request` (validated) expanded again, checked against the
    content hashes the archive recorded (format 3 sweeps).

    ArchiveError when they differ: this version resolves the request to other physics than the
    one that computed the archive (read it with that version)."""
    hashes = study.study.variant_hashes
    if hashes is None:
        return [Variant.model_validate(v) for v in study.variants]
    variants = request.resolve()
    if content_hashes(variants) != list(hashes):
        raise ArchiveError(
            f"archive {study.path}: its request now resolves to variants other than the "
            f"{len(hashes)} it recorded (their content hashes differ: this version of railsweep "
            "resolves some parameter otherwise); read it with the version that wrote it")
    return variants


def document_from_chunks(request: StudyRequest, variants: Sequence[Variant],
                         chunks: Iterable[ArchivedChunk], *, study_id: str,
                         status: StudyState | None, modes: ModesCache | None = None
                         ) -> dict[str, Any]:
    """The results document of `request` from archived chunks (their arrays bitwise as received).

    `modes` caches the absorber modes by variant hash across documents of the same study.
    """
    arrays: dict[int | str, list[dict[str, Any]]] = {}
    for chunk in chunks:
        arrays.setdefault(chunk.variant_id, []).append(chunk.arrays)
    return build_results_document(request, arrays, study_id=study_id, status=status,
                                  variants=variants, modes=modes)


def results_document(source: ArchivedStudy | str | Path) -> dict[str, Any]:
    """The results document of an archived study, equal to the one the API served live.

    Same builder, request, variants and chunk arrays; an unfinished archive gives a partial
    document with status null.
    """
    study = source if isinstance(source, ArchivedStudy) else read_archive(source)
    # the archive's work was accepted by the server that ran it: do not re-apply a local cap
    request = StudyRequest.model_validate(study.request, context={"max_work": ACCEPTED_MAX_WORK})
    variants = archived_variants(study, request)
    status = study.summary.status if study.summary is not None else None
    return document_from_chunks(request, variants, iter_chunks_in_time_order(study),
                                study_id=study.study_id, status=status)
