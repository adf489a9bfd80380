"""Results written a variant at a time: the JSON document, the CSV table and Parquet, in memory
bounded by a batch of variants, not by the study.

A 393,216-point study's JSON document built whole lifted serve from 300 MB to 904 MB (Python
floats), and both tables were built from that document. Here the variant documents arrive one
by one (services.coordinator.results_stream reads their arrays back from the archive a batch at
a time) and each is written out and dropped. The streamed JSON is the same document with its
`study` object after `variants` (its `complete` is known at the end); the tables' header comes
first, from documents of the same variants without values (`table_header`), so every column
exists before the first row.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Iterator, Mapping
from typing import IO, Any

from schemas.json_numbers import dumps
from services.results.tables import column_header, column_unit, result_rows, variant_columns

#: variant x frequency points whose arrays and documents are held at once (~50 MB)
BATCH_POINTS = 1 << 14


def json_chunks(version: int, study: Mapping[str, Any], docs: Iterable[Mapping[str, Any]],
                complete: bool = True) -> Iterator[bytes]:
    """The results document as UTF-8 JSON pieces: ``{"version", "variants", "study"}``, the
    variants as they come, non-finite numbers as null. `study` is the document's study object
    without `complete`, which is True when `complete` is and every variant is complete."""
    yield f'{{"version":{int(version)},"variants":['.encode()
    every = complete
    for n, doc in enumerate(docs):
        every = every and bool(doc.get("complete"))
        yield (b"," if n else b"") + dumps(doc, ensure_ascii=False,
                                           separators=(",", ":")).encode("utf-8")
    tail = {**study, "complete": every}
    yield b'],"study":' + dumps(tail, ensure_ascii=False, separators=(",", ":")).encode() + b"}"


def table_header(skeletons: Iterable[Mapping[str, Any]]) -> list[str]:
    """The table's columns (names without units) for variant documents shaped like
    `skeletons` (the same outputs, absorber and grid; values may be null)."""
    return result_rows({"variants": list(skeletons)})[0]


def csv_chunks(header: list[str], docs: Iterable[Mapping[str, Any]]) -> Iterator[bytes]:
    """The CSV table (services.results.tables.results_csv's text) as UTF-8 pieces, a variant
    at a time."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([column_header(name) for name in header])
    for position, doc in enumerate(docs):
        columns = variant_columns(doc, position)
        nf = len(columns["frequency_hz"])
        empty = [None] * nf
        writer.writerows(zip(*(columns.get(name, empty) for name in header), strict=True))
        yield out.getvalue().encode("utf-8")
        out.seek(0)
        out.truncate()
    yield out.getvalue().encode("utf-8")


def _kind(name: str) -> Any:
    import pyarrow as pa

    if name in ("label", "content_hash"):
        return pa.string()
    if name == "variant":
        return pa.int64()
    if name.startswith("decay_rate_unreliable"):
        return pa.bool_()
    return pa.float64()


def write_parquet(header: list[str], docs: Iterable[Mapping[str, Any]], out: IO[bytes],
                  study_id: str | None) -> None:
    """The table as Parquet into `out`: typed columns (float64 numbers, boolean flags, string
    ids), each unit in its field's metadata, the CSV header in the schema's metadata; a row
    group per batch of BATCH_POINTS rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = []
    for name in header:
        unit = column_unit(name)
        fields.append(pa.field(name, _kind(name), metadata={"unit": unit} if unit else None))
    schema = pa.schema(fields, metadata={
        "railsweep.csv_header": json.dumps([column_header(n) for n in header]),
        "railsweep.study_id": str(study_id or "")})
    batches: list[Any] = []
    rows = 0
    with pq.ParquetWriter(out, schema, compression="zstd") as writer:
        for position, doc in enumerate(docs):  # each variant to Arrow at once: 8 bytes a value
            columns = variant_columns(doc, position)
            nf = len(columns["frequency_hz"])
            arrays = []
            for field in schema:
                values = columns.get(field.name) or [None] * nf
                if field.type == pa.float64():
                    values = [None if v is None or isinstance(v, str) else float(v)
                              for v in values]
                arrays.append(pa.array(values, type=field.type))
            batches.append(pa.RecordBatch.from_arrays(arrays, schema=schema))
            rows += nf
            if rows >= BATCH_POINTS:
                writer.write_table(pa.Table.from_batches(batches, schema=schema))
                batches, rows = [], 0
        if batches:
            writer.write_table(pa.Table.from_batches(batches, schema=schema))
