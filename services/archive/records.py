"""The JSON records on the archive's MCAP channels and the exact JSON encoding of numpy arrays.

The small records (study, progress, summary, trial) are `json` messages described by a
`jsonschema` schema (the pydantic model's `model_json_schema()`), so Foxglove and the mcap library
read them without railsweep. Archive format 3 (SCHEMA_VERSION) writes a sweep's variants as their
content hashes only (`StudyRecord.variant_hashes`: the variants are the request's sweep expanded
again, schemas.sweep), and its chunk records hold the EN 15461 receptances as |u|^2
(`en15461_receptance_sq`, schemas.chunk_check; readers take the complex form of earlier ones as
well); format 2 wrote every variant document. Since format 2 /chunk records are
protobuf (services.archive.chunk_codec); format 1 stored them as the JSON `ChunkRecord` below,
which the reader still decodes.

Arrays are stored flat in C order with their dtype and shape; complex arrays as separate `re` and
`im` lists. Finite floats are written with Python's shortest round-trip repr, so decoding gives
bitwise the same float64 values; the non-finite values nan, inf and -inf (which strict JSON cannot
hold) are written as the strings "NaN", "Infinity" and "-Infinity" (pydantic's convention). NaN
payload bits are not kept: every decoded NaN is numpy's canonical quiet NaN.
"""

from __future__ import annotations

import re
from typing import Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictFloat,
    StrictInt,
    model_validator,
)

from core.errors import InputError
from schemas.arrays import DTYPES, ArrayDtype, dtype_name
from schemas.study import StudyRequest
from schemas.variant import Variant

SCHEMA_VERSION = 3  # the archive format this code writes (1: JSON /chunk records, 2: every
#: variant document on /study)
JSON_CHUNKS_VERSION = 1

TOPIC_STUDY = "/study"
TOPIC_CHUNK = "/chunk"
TOPIC_PROGRESS = "/progress"
TOPIC_SUMMARY = "/summary"
TOPIC_TRIAL = "/trial"
TOPIC_INDEX = "/index"

_STUDY_ID_RE = re.compile(
    r"^(?:[0-9a-f]{8,64}|[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12})$")

NonFinite = Literal["NaN", "Infinity", "-Infinity"]
# strict: a string other than the three above is refused rather than parsed as a number
Scalar = StrictFloat | StrictInt | StrictBool | NonFinite
_NONFINITE_TEXT = {"nan": "NaN", "inf": "Infinity", "-inf": "-Infinity"}


class InvalidStudyId(InputError):
    """A study id that is not a server-generated hex or UUID id (it would name a file)."""


def check_study_id(study_id: str) -> str:
    """Return `study_id` if it is 8-64 lowercase hex digits or a canonical UUID; else raise.

    Archive file names are built from it, so anything else (paths, dots, user text) is refused.
    """
    if not isinstance(study_id, str) or not _STUDY_ID_RE.fullmatch(study_id):
        raise InvalidStudyId(
            "study id must be a server-generated id (8-64 lowercase hex digits or a canonical "
            f"UUID), got {study_id!r:.80}")
    return study_id


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ArrayRecord(_Record):
    """One numpy array, flat in C order: `re` holds the values (real parts if complex)."""

    dtype: ArrayDtype
    shape: list[int] = Field(description="array shape; len(re) == prod(shape)")
    re: list[Scalar] = Field(description="values (real parts of a complex array), C order")
    im: list[Scalar] | None = Field(None, description="imaginary parts; only for dtype <c16")

    @model_validator(mode="after")
    def _consistent(self) -> ArrayRecord:
        size = int(np.prod(self.shape, dtype=np.int64)) if self.shape else 1
        if any(n < 0 for n in self.shape) or len(self.re) != size:
            raise ValueError(f"array has {len(self.re)} values but shape {self.shape}")
        if (self.dtype == "<c16") != (self.im is not None):
            raise ValueError("im must be present exactly when dtype is <c16")
        if self.im is not None and len(self.im) != size:
            raise ValueError(f"array has {len(self.im)} imaginary parts but shape {self.shape}")
        return self


def _float_list(values: np.ndarray) -> list[Any]:
    out: list[Any] = values.tolist()
    bad = ~np.isfinite(values)
    if bad.any():
        for i in np.flatnonzero(bad):
            out[i] = _NONFINITE_TEXT[str(values[i])]
    return out


def encode_array(value: Any) -> dict[str, Any]:
    """`value` as an ArrayRecord-shaped dict (plain JSON types; see the module docstring)."""
    arr = np.asarray(value)
    name = dtype_name(arr)
    flat = np.ascontiguousarray(arr, dtype=DTYPES[name]).reshape(-1)
    record: dict[str, Any] = {"dtype": name, "shape": [int(n) for n in arr.shape]}
    if name == "<c16":
        record["re"] = _float_list(flat.real)
        record["im"] = _float_list(flat.imag)
    elif name == "<f8":
        record["re"] = _float_list(flat)
    else:
        record["re"] = flat.tolist()
    return record


def decode_array(record: ArrayRecord) -> np.ndarray:
    """The numpy array an ArrayRecord holds (bitwise equal to what `encode_array` was given)."""
    dtype = DTYPES[record.dtype]
    shape = tuple(record.shape)
    if record.dtype == "<c16":
        out = np.empty(len(record.re), dtype=dtype)
        out.real = np.asarray(record.re, dtype=np.float64)
        out.imag = np.asarray(record.im, dtype=np.float64)
        return out.reshape(shape)
    return np.asarray(record.re, dtype=dtype).reshape(shape)


class ChunkRecord(_Record):
    """One chunk result on /chunk in archive format 1 (JSON): its variant, frequencies and every
    output array. Read only: format 2 writes chunk.proto's ChunkRecord instead."""

    schema_version: int = JSON_CHUNKS_VERSION
    study_id: str
    chunk_id: str
    variant_id: str = Field(description="content hash of the resolved variant")
    worker_id: str
    attempt: int = Field(1, ge=1)
    elapsed_s: float = Field(0.0, description="worker time spent on the chunk, s")
    frequency_hz: list[float] = Field(description="frequencies of this chunk, Hz")
    arrays: dict[str, ArrayRecord] = Field(
        description="every array of the chunk result, by name (as on the bus)")


class StudyRecord(_Record):
    """The first message on /study: the request as submitted and its resolved variants.

    Read leniently (request and variants as plain JSON) so that an archive written by another
    version still opens; the channel's schema is `StudyRecordSchema`, the typed form.
    """

    schema_version: int = SCHEMA_VERSION
    study_id: str
    request: dict[str, Any] = Field(description="the study request (schemas.study.StudyRequest)")
    variants: list[dict[str, Any]] = Field(
        default_factory=list,
        description="its resolved variants in order (schemas.variant.Variant); empty for a "
                    "sweep, whose variants are its request expanded again")
    variant_hashes: list[str] | None = Field(
        None, description="a sweep's variants' content hashes in order (format 3), checked "
                          "against its request expanded again when read")
    chunk_ids: list[str] | None = Field(
        None, description="every planned chunk id, if the coordinator recorded its plan")
    meta: dict[str, Any] = Field(default_factory=dict,
                                 description="coordinator bookkeeping (name, tags, chunk size)")


class IndexRecord(_Record):
    """The index a finished archive carries on /index, just before its /summary: what a restart
    needs of every chunk without reading the chunks (their ids, workers and times), and the
    progress records, so a restore reads the /study, /index and /summary MCAP chunks only."""

    schema_version: int = SCHEMA_VERSION
    study_id: str
    chunks: list[tuple[str, str, str, int, float, int]] = Field(
        description="per archived chunk, in archive order: chunk_id, variant_id, worker_id, "
                    "attempt, elapsed_s (s), log_time (ns since the epoch)")
    progress: list[dict[str, Any]] = Field(
        default_factory=list, description="every /progress record (schemas.messages."
                                          "ProgressEvent), in order")


class TrialArchiveRecord(_Record):
    """One finished trial of a design study on /trial (services.design.trials.TrialRecord)."""

    schema_version: int = SCHEMA_VERSION
    study_id: str
    trial: dict[str, Any] = Field(description="number, params, state, values, constraints, "
                                              "stage, error, extra")


class StudyRecordSchema(StudyRecord):
    """StudyRecord with the request and variants typed: the JSON schema of the /study channel."""

    model_config = ConfigDict(title="StudyRecord")

    request: StudyRequest  # type: ignore[assignment]
    variants: list[Variant]  # type: ignore[assignment]
