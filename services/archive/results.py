"""The one way from archived chunks to a results document (replay, and the coordinator once a
study's arrays live only in its finished archive)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from schemas.base import ACCEPTED_MAX_WORK
from schemas.results import ModesCache, build_results_document
from schemas.status import StudyState
from schemas.study import StudyRequest
from schemas.variant import Variant
from services.archive.reader import (
    ArchivedChunk,
    ArchivedStudy,
    iter_chunks_in_time_order,
    read_archive,
)


def document_from_chunks(request: StudyRequest, variants: list[Variant],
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
    variants = [Variant.model_validate(v) for v in study.variants]
    status = study.summary.status if study.summary is not None else None
    return document_from_chunks(request, variants, iter_chunks_in_time_order(study),
                                study_id=study.study_id, status=status)
