"""Flatten a results document into one CSV table: a row per (variant, frequency)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

# Keys whose lists are not per-frequency outputs (inputs, index ranges, mode tables), even when
# their length happens to equal the number of frequencies.
_SKIP = frozenset({"parameters", "params", "resolved", "request", "outputs", "transfer_z",
                   "overrides", "missing", "absorber_modes"})
# Leading columns: which variant a row belongs to (its index, label and content hash).
_IDENTITY = ("variant", "label", "content_hash")


def _per_frequency(obj: Any, prefix: str, nf: int) -> Iterator[tuple[str, list[Any]]]:
    """Yield (column, values) for every list of length ``nf`` of scalars under ``obj``."""
    if isinstance(obj, Mapping):
        for key, value in obj.items():
            if key in _SKIP:
                continue
            yield from _per_frequency(value, f"{prefix}.{key}" if prefix else str(key), nf)
    elif isinstance(obj, list):
        if len(obj) == nf and all(v is None or isinstance(v, int | float | str) for v in obj):
            yield prefix, obj
        elif all(isinstance(v, Mapping | list) for v in obj):
            for i, item in enumerate(obj):
                label = item.get("z") if isinstance(item, Mapping) else None
                name = f"{prefix}[{label if label is not None else i}]"
                yield from _per_frequency(item, name, nf)


def results_csv(document: Mapping[str, Any]) -> str:
    """CSV text: ``variant`` (index), ``label``, ``content_hash``, ``frequency_hz`` (Hz), then
    every per-frequency array of the document (SI units as in the JSON).

    Complex arrays stored as ``{"re": [...], "im": [...]}`` become ``<name>.re`` and
    ``<name>.im``; lists of per-point objects are indexed by their ``z`` (m) when they have one.
    """
    header: dict[str, None] = dict.fromkeys(_IDENTITY + ("frequency_hz",))
    rows: list[dict[str, Any]] = []
    for position, variant in enumerate(document.get("variants", [])):
        freqs = variant.get("frequency_hz") or []
        identity = {"variant": variant.get("index", position), "label": variant.get("label"),
                    "content_hash": variant.get("content_hash")}
        columns = [(name, values) for name, values in _per_frequency(variant, "", len(freqs))
                   if name != "frequency_hz"]
        for name, _ in columns:
            header.setdefault(name, None)
        for i, f in enumerate(freqs):
            row = {**identity, "frequency_hz": f}
            row.update({name: values[i] for name, values in columns})
            rows.append(row)
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(header), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> Path:
    """A CSV file with a header row."""
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([_csv_value(x) for x in row])
    return path


def _csv_value(x: Any) -> Any:
    if isinstance(x, float | np.floating):
        return "" if not math.isfinite(float(x)) else f"{float(x):.6g}"
    return x
