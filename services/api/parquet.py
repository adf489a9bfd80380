"""The results table as Parquet: the CSV's columns (services.results.tables), typed, with units.

Each column keeps the CSV's name without the unit; the unit is in the field's metadata
(``unit``) and the whole header in the schema's metadata (``railsweep.csv_header``, JSON), so
pandas, polars or pyarrow users get numbers as float64 (null where the CSV cell is empty), flags as
booleans and ids as strings, without parsing text.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from typing import Any

from services.results.stream import write_parquet
from services.results.tables import result_rows

MEDIA_TYPE = "application/vnd.apache.parquet"


def results_parquet(document: Mapping[str, Any]) -> bytes:
    """The results document's table (one row per variant and frequency) as Parquet bytes."""
    out = io.BytesIO()
    write_parquet(result_rows(document)[0], document.get("variants", []), out,
                  (document.get("study") or {}).get("id"))
    return out.getvalue()
