"""Bus messages between coordinator and workers, each with a `schema_version`, as binary frames.

Every message is a pydantic model; `to_bytes()` frames it with `schemas.arrays.encode_frame` (JSON
header of the scalar fields, raw little-endian buffers for the array fields) and
`decode_message(data)` / `Cls.from_bytes(data)` reverse it. Anything that is not a valid frame of a
known kind and of this SCHEMA_VERSION raises `MalformedMessage` (a ValueError): log it and drop it.

Array fields: a field typed `np.ndarray` travels as one array named after the field; a field typed
`dict[str, np.ndarray]` travels as arrays named ``<field>.<key>``.
"""

from __future__ import annotations

import enum
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from schemas.arrays import MalformedMessage, decode_frame, encode_frame

SCHEMA_VERSION = 1

__all__ = [
    "SCHEMA_VERSION", "MalformedMessage", "Kind", "BusMessage", "WorkRequest", "ChunkTask",
    "IdleReply", "ChunkResult", "ProgressEvent", "StudySummary", "CancelNotice", "decode_message",
]


class Kind(enum.IntEnum):
    """Frame kind codes (byte 5 of a frame)."""

    WORK_REQUEST = 1
    CHUNK_TASK = 2
    IDLE = 3
    CHUNK_RESULT = 4
    PROGRESS = 5
    SUMMARY = 6
    CANCEL = 7


class BusMessage(BaseModel):
    """Base of every bus message: versioned, framed as binary by `to_bytes`."""

    model_config = ConfigDict(arbitrary_types_allowed=True, extra="forbid", frozen=True)

    KIND: ClassVar[Kind]
    ARRAY_FIELDS: ClassVar[tuple[str, ...]] = ()
    ARRAY_DICT_FIELDS: ClassVar[tuple[str, ...]] = ()

    schema_version: int = SCHEMA_VERSION

    def to_bytes(self) -> bytes:
        """This message as one binary frame."""
        exclude = set(self.ARRAY_FIELDS) | set(self.ARRAY_DICT_FIELDS)
        header = self.model_dump(mode="json", exclude=exclude)
        arrays: dict[str, np.ndarray] = {name: getattr(self, name) for name in self.ARRAY_FIELDS}
        for name in self.ARRAY_DICT_FIELDS:
            for key, value in getattr(self, name).items():
                arrays[f"{name}.{key}"] = value
        return encode_frame(int(self.KIND), header, arrays)

    @classmethod
    def from_bytes(cls, data: bytes | bytearray | memoryview) -> Any:
        """Decode a frame that must hold this message class; MalformedMessage otherwise."""
        msg = decode_message(data)
        if not isinstance(msg, cls):
            raise MalformedMessage(f"expected a {cls.__name__}, got a {type(msg).__name__}")
        return msg


def _as_array(value: Any) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise ValueError("must be a numpy array")
    return value


class WorkRequest(BusMessage):
    """A worker asks for one more chunk; `held` lists the chunk ids it still holds."""

    KIND: ClassVar[Kind] = Kind.WORK_REQUEST
    worker_id: str
    capacity: int = Field(1, ge=1)
    held: list[str] = Field(default_factory=list)


class ChunkTask(BusMessage):
    """One leased chunk: compute `variant` (a schemas.study.Variant as JSON) at `frequency_hz`."""

    KIND: ClassVar[Kind] = Kind.CHUNK_TASK
    ARRAY_FIELDS: ClassVar[tuple[str, ...]] = ("frequency_hz",)
    study_id: str
    chunk_id: str
    attempt: int = Field(1, ge=1)
    lease_seconds: float = Field(gt=0)
    variant: dict[str, Any]
    options: dict[str, Any] = Field(default_factory=dict)
    frequency_hz: np.ndarray
    lease_token: str = Field("", max_length=128,
                             description="random; the result must echo it to be accepted")

    @field_validator("frequency_hz")
    @classmethod
    def _frequencies(cls, v: Any) -> np.ndarray:
        return _as_array(v)


class IdleReply(BusMessage):
    """No chunk for this worker now; ask again (the coordinator held the query `waited_s`)."""

    KIND: ClassVar[Kind] = Kind.IDLE
    waited_s: float = 0.0
    reason: Literal["no-work", "at-capacity", "stopping"] = "no-work"


class ChunkResult(BusMessage):
    """The outcome of one chunk: every output array, or the solver's error message."""

    KIND: ClassVar[Kind] = Kind.CHUNK_RESULT
    ARRAY_DICT_FIELDS: ClassVar[tuple[str, ...]] = ("arrays",)
    study_id: str
    chunk_id: str
    worker_id: str
    attempt: int = Field(1, ge=1)
    elapsed_s: float = 0.0
    error: str | None = None
    arrays: dict[str, np.ndarray] = Field(default_factory=dict)
    lease_token: str = Field("", max_length=128, description="the ChunkTask's lease_token")

    @field_validator("arrays")
    @classmethod
    def _arrays(cls, v: dict[str, Any]) -> dict[str, np.ndarray]:
        return {str(k): _as_array(a) for k, a in v.items()}


class ProgressEvent(BusMessage):
    """Progress of one study (also an archive and SSE record)."""

    KIND: ClassVar[Kind] = Kind.PROGRESS
    study_id: str
    chunks_done: int = Field(ge=0)
    chunks_total: int = Field(ge=0)
    elapsed_s: float = Field(0.0, ge=0)
    eta_seconds: float | None = None


class StudySummary(BusMessage):
    """Final record of a study: how it ended and what it cost."""

    KIND: ClassVar[Kind] = Kind.SUMMARY
    study_id: str
    status: Literal["done", "failed", "cancelled"]
    chunks_done: int = Field(ge=0)
    chunks_total: int = Field(ge=0)
    elapsed_s: float = Field(0.0, ge=0)
    error: str | None = None
    workers: list[str] = Field(default_factory=list)


class CancelNotice(BusMessage):
    """The study was cancelled: workers drop its chunks."""

    KIND: ClassVar[Kind] = Kind.CANCEL
    study_id: str


_BY_KIND: dict[int, type[BusMessage]] = {
    int(cls.KIND): cls
    for cls in (WorkRequest, ChunkTask, IdleReply, ChunkResult, ProgressEvent, StudySummary,
                CancelNotice)
}


def decode_message(data: bytes | bytearray | memoryview) -> BusMessage:
    """Decode any bus message; MalformedMessage for garbage, unknown kinds or other versions."""
    frame = decode_frame(data)
    cls = _BY_KIND.get(frame.kind)
    if cls is None:
        raise MalformedMessage(f"unknown message kind {frame.kind}")
    version = frame.header.get("schema_version")
    if version != SCHEMA_VERSION:
        raise MalformedMessage(
            f"{cls.__name__} schema_version {version!r} is not supported (expected "
            f"{SCHEMA_VERSION})")
    fields: dict[str, Any] = dict(frame.header)
    for name in cls.ARRAY_FIELDS:
        if name not in frame.arrays:
            raise MalformedMessage(f"{cls.__name__} frame lacks array {name!r}")
        fields[name] = frame.arrays[name]
    for name in cls.ARRAY_DICT_FIELDS:
        prefix = f"{name}."
        fields[name] = {k[len(prefix):]: a for k, a in frame.arrays.items() if k.startswith(prefix)}
    try:
        return cls.model_validate(fields)
    except ValidationError as exc:
        raise MalformedMessage(f"invalid {cls.__name__}: {exc.error_count()} error(s): "
                               f"{exc.errors()[0]['loc']} {exc.errors()[0]['msg']}") from None
