"""The results endpoint's responses: a finished study's JSON, CSV or Parquet written a batch of
variants at a time (services.results.stream), a document built whole sent as it is."""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterator
from typing import IO, Any, Literal

from fastapi import Response
from fastapi.responses import PlainTextResponse, StreamingResponse

from services.api.parquet import MEDIA_TYPE as PARQUET_MEDIA_TYPE
from services.api.parquet import results_parquet
from services.api.responses import FiniteJSONResponse
from services.coordinator.results_view import StreamedResults
from services.results.stream import csv_chunks, json_chunks, table_header, write_parquet
from services.results.tables import results_csv


def results_response(results: StreamedResults, format: Literal["json", "csv", "parquet"],
                     computed: bool) -> Response:
    """`results` as `format`; `computed`: only the variants with a computed frequency (the
    coordinator left the others out of a streamed study already)."""
    if results.built is None:  # a finished study: written a batch of variants at a time
        if format == "csv":
            return StreamingResponse(csv_chunks(table_header(results.skeletons()),
                                                results.docs()), media_type="text/csv")
        if format == "parquet":
            return _file_response(lambda out: write_parquet(
                table_header(results.skeletons()), results.docs(), out, results.study_id),
                PARQUET_MEDIA_TYPE)
        return StreamingResponse(json_chunks(results.version, results.study, results.docs(),
                                             results.whole), media_type="application/json")
    document = results.built
    if computed:
        document = {**document, "variants": [v for v in document.get("variants", [])
                                             if _computed_any(v)]}
    if format == "csv":
        return PlainTextResponse(results_csv(document), media_type="text/csv")
    if format == "parquet":
        return Response(results_parquet(document), media_type=PARQUET_MEDIA_TYPE)
    return FiniteJSONResponse(document)


def _file_response(write: Callable[[IO[bytes]], None], media_type: str) -> StreamingResponse:
    """`write`'s bytes, spooled to an anonymous temporary file (not memory), then streamed."""
    spool = tempfile.TemporaryFile()
    try:
        write(spool)
        spool.seek(0)
    except BaseException:
        spool.close()
        raise

    def chunks() -> Iterator[bytes]:
        with spool:
            while block := spool.read(1 << 20):
                yield block

    return StreamingResponse(chunks(), media_type=media_type)


def _computed_any(variant: dict[str, Any]) -> bool:
    """True when some frequency of the variant was computed (its `missing` does not cover all)."""
    total = len(variant.get("frequency_hz") or [])
    gaps = sum(stop - start for start, stop in variant.get("missing") or [])
    return total > gaps


