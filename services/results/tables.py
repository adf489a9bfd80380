"""Flatten a results document into one CSV table: a row per (variant, frequency)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from core.metrics import ENERGY_REFERENCE

# Keys whose lists are not per-frequency outputs (inputs, index ranges, mode tables, per-band
# values: `bands`, `noise`), even when their length happens to equal the number of frequencies
# (a grid of band centres has one frequency per band).
_SKIP = frozenset({"parameters", "params", "resolved", "request", "outputs", "transfer_z",
                   "overrides", "missing", "absorber_modes", "bands", "noise"})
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


RECEPTANCE_UNIT = "m/N"
ENERGY_UNIT = "m^3 s^-2 N^-2"


def _unit(name: str) -> str | None:
    """The unit of a per-frequency column (None for flags and unknown series)."""
    if name.startswith(("point_receptance", "transfer_receptance")):
        return RECEPTANCE_UNIT
    if name.startswith(("energy", "rigid_bending")):
        return ENERGY_UNIT
    if name.startswith("decay_rate") and not name.startswith("decay_rate_unreliable"):
        return "dB/m"
    return None


def _level(values: Sequence[Any], reference: float, power: bool) -> list[float | None]:
    """dB of each value (10 log10 of energies, 20 log10 of magnitudes) re `reference`."""
    out: list[float | None] = []
    for v in values:
        ok = isinstance(v, int | float) and math.isfinite(v) and v > 0
        out.append((10.0 if power else 20.0) * math.log10(v / reference) if ok else None)
    return out


def _with_derived(columns: list[tuple[str, list[Any]]]) -> list[tuple[str, list[Any]]]:
    """Magnitude and level beside each complex series' re/im, a level beside each energy."""
    out: list[tuple[str, list[Any]]] = []
    names = [n for n, _ in columns]
    for k, (name, values) in enumerate(columns):
        out.append((name, values))
        base = name[:-3]
        if name.endswith(".im") and k > 0 and names[k - 1] == f"{base}.re":
            re = columns[k - 1][1]
            mag = [math.hypot(a, b) if isinstance(a, int | float) and isinstance(b, int | float)
                   else None for a, b in zip(re, values, strict=True)]
            out.append((f"{base}.abs", mag))
            out.append((f"{base}.level", _level(mag, 1.0, power=False)))
        elif _unit(name) == ENERGY_UNIT:
            out.append((f"{name}.level", _level(values, ENERGY_REFERENCE, power=True)))
    return out


def column_header(name: str) -> str:
    """A column's name with its unit: ``point_receptance.re [m/N]``,
    ``point_receptance.level [dB re 1 m/N]``, ``energy.rail.level [dB re 1e-18 ...]``."""
    unit = _unit(name)
    if unit is None:
        return name
    if name.endswith(".level"):
        ref = "1" if unit == RECEPTANCE_UNIT else f"{ENERGY_REFERENCE:g}"
        return f"{name} [dB re {ref} {unit}]"
    return f"{name} [{unit}]"


def results_csv(document: Mapping[str, Any]) -> str:
    """CSV text: ``variant`` (index), ``label``, ``content_hash``, ``frequency_hz`` (Hz), then
    every per-frequency array of the document, its unit in the header (``name [unit]``).

    Complex arrays stored as ``{"re": [...], "im": [...]}`` become ``<name>.re``, ``<name>.im``,
    ``<name>.abs`` (magnitude) and ``<name>.level`` (dB re 1 m/N); each energy gets a
    ``<name>.level`` (dB re core.metrics.ENERGY_REFERENCE); lists of per-point objects are
    indexed by their ``z`` (m) when they have one. Unknown values are empty cells.
    """
    header, rows = result_rows(document)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([column_header(name) for name in header])
    writer.writerows([[row.get(name) for name in header] for row in rows])
    return out.getvalue()


def result_rows(document: Mapping[str, Any]) -> tuple[list[str], list[dict[str, Any]]]:
    """(column names in order, rows as {column: value}) of `results_csv`'s table (the names
    without their units: `column_header` adds them)."""
    header: dict[str, None] = dict.fromkeys(_IDENTITY + ("frequency_hz",))
    rows: list[dict[str, Any]] = []
    for position, variant in enumerate(document.get("variants", [])):
        columns = variant_columns(variant, position)
        for name in columns:
            header.setdefault(name, None)
        names = list(columns)
        rows.extend(dict(zip(names, values, strict=True))
                    for values in zip(*columns.values(), strict=True))
    return list(header), rows


def variant_columns(variant: Mapping[str, Any], position: int = 0) -> dict[str, list[Any]]:
    """One variant's part of the table, by column (`result_rows`'s names, in order): the
    identity columns repeated, ``frequency_hz``, then every per-frequency series and the
    magnitudes and levels derived from them. `position` is the variant's place in its document
    (its index when it has none)."""
    freqs = list(variant.get("frequency_hz") or [])
    nf = len(freqs)
    out: dict[str, list[Any]] = {
        "variant": [variant.get("index", position)] * nf, "label": [variant.get("label")] * nf,
        "content_hash": [variant.get("content_hash")] * nf, "frequency_hz": freqs}
    out.update(_with_derived([(name, values) for name, values
                              in _per_frequency(variant, "", nf) if name != "frequency_hz"]))
    return out


def column_unit(name: str) -> str | None:
    """The unit of a column of `result_rows` (``Hz``, ``m/N``, ``dB re 1 m/N``, ...), or None."""
    if name == "frequency_hz":
        return "Hz"
    header = column_header(name)
    return header[len(name) + 2:-1] if header != name else None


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
