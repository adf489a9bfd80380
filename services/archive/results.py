"""The results document of an archived study, built as the API builds it live."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from services.archive.reader import ArchivedStudy, iter_chunks_in_time_order, read_archive


def results_document(source: ArchivedStudy | str | Path) -> dict[str, Any]:
    """The results document of an archived study, built as the API builds it live.

    Same builder (schemas.results.build_results_document), same request, variants and chunk
    arrays (bitwise as received), so a finished study's document equals the one served live.
    An unfinished archive gives a partial document with status null.
    """
    from schemas.base import ACCEPTED_MAX_WORK
    from schemas.results import build_results_document
    from schemas.study import StudyRequest
    from schemas.variant import Variant

    study = source if isinstance(source, ArchivedStudy) else read_archive(source)
    # the archive's work was accepted by the server that ran it: do not re-apply a local cap
    request = StudyRequest.model_validate(study.request, context={"max_work": ACCEPTED_MAX_WORK})
    variants = [Variant.model_validate(v) for v in study.variants]
    arrays: dict[int | str, list[dict[str, Any]]] = {}
    for chunk in iter_chunks_in_time_order(study):
        arrays.setdefault(chunk.variant_id, []).append(chunk.arrays)
    status = study.summary.status if study.summary is not None else None
    return build_results_document(request, arrays, study_id=study.study_id, status=status,
                                  variants=variants)
