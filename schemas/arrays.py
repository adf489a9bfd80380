"""Compact binary framing of a small JSON header plus raw little-endian numpy arrays.

Frame layout (all integers little-endian)::

    offset  size  field
    0       4     magic b"RSWB"
    4       1     frame format version (FRAME_VERSION)
    5       1     message kind code (see schemas.messages.Kind)
    6       2     reserved, zero
    8       4     H: header length in bytes
    12      H     header: UTF-8 JSON object; its "arrays" member lists [name, dtype, shape] for each
                  array, in payload order
    ...           zero padding to a multiple of 8 bytes
    ...           each array's raw bytes in C order, each padded with zeros to a multiple of 8 bytes

dtypes are ``<f8`` (float64), ``<c16`` (complex128, real/imaginary interleaved), ``<i8`` and
``|b1``. The frame must end exactly after the last array: any other length, an unknown magic,
version or dtype, or a header that is not a JSON object raises `MalformedMessage` (a ValueError),
which callers log and drop. Decoded arrays are read-only views into one copy of the frame's bytes
(copying each again cost the coordinator ~0.3 ms a chunk), bitwise equal to what was encoded.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from core.errors import DataError

MAGIC = b"RSWB"
FRAME_VERSION = 1
_PREFIX = struct.Struct("<4sBBHI")
MAX_HEADER_BYTES = 16 * 1024 * 1024
MAX_NDIM = 6
#: The array dtypes of bus frames and archive records, by name (little-endian, bool as one byte).
ArrayDtype = Literal["<f8", "<c16", "<i8", "|b1"]
DTYPES: dict[str, np.dtype] = {name: np.dtype(name) for name in get_args(ArrayDtype)}


class MalformedMessage(DataError):
    """Bytes that are not a valid railsweep frame (garbage, truncated, foreign or wrong version)."""


@dataclass
class Frame:
    """A decoded frame: kind code, JSON header (without "arrays") and named arrays."""

    kind: int
    header: dict[str, Any]
    arrays: dict[str, np.ndarray] = field(default_factory=dict)


def _pad(n: int) -> int:
    return (-n) % 8


def dtype_name(arr: np.ndarray) -> str:
    """The wire/archive dtype of an array: <f8, <c16, <i8 or |b1 (TypeError for anything else)."""
    kind = arr.dtype.kind
    if kind == "f":
        return "<f8"
    if kind == "c":
        return "<c16"
    if kind in "iu":
        return "<i8"
    if kind == "b":
        return "|b1"
    raise TypeError(f"cannot encode an array of dtype {arr.dtype}")


def encode_frame(kind: int, header: Mapping[str, Any],
                 arrays: Mapping[str, np.ndarray] | None = None) -> bytes:
    """Frame `header` (JSON-able, without an "arrays" key) and `arrays` into bytes."""
    if "arrays" in header:
        raise ValueError("header must not have an 'arrays' member: it is reserved for the framing")
    if not 0 <= kind <= 255:
        raise ValueError(f"kind must fit in one byte, got {kind}")
    specs: list[list[Any]] = []
    buffers: list[bytes] = []
    for name, value in (arrays or {}).items():
        arr = np.asarray(value)
        dtype = dtype_name(arr)
        data = np.ascontiguousarray(arr, dtype=DTYPES[dtype]).tobytes()
        specs.append([str(name), dtype, [int(n) for n in arr.shape]])
        buffers.append(data + b"\0" * _pad(len(data)))
    head = json.dumps({**header, "arrays": specs}, separators=(",", ":"),
                      allow_nan=False).encode()
    parts = [_PREFIX.pack(MAGIC, FRAME_VERSION, kind, 0, len(head)), head,
             b"\0" * _pad(_PREFIX.size + len(head)), *buffers]
    return b"".join(parts)


def _parse_specs(raw: Any) -> list[tuple[str, np.dtype, tuple[int, ...]]]:
    if not isinstance(raw, list):
        raise MalformedMessage("frame header 'arrays' must be a list")
    specs = []
    for item in raw:
        if not (isinstance(item, list) and len(item) == 3 and isinstance(item[0], str)
                and item[1] in DTYPES and isinstance(item[2], list) and len(item[2]) <= MAX_NDIM
                and all(isinstance(n, int) and not isinstance(n, bool) and n >= 0
                        for n in item[2])):
            raise MalformedMessage(f"bad array descriptor in frame header: {item!r:.200}")
        specs.append((item[0], DTYPES[item[1]], tuple(item[2])))
    return specs


def decode_frame(data: bytes | bytearray | memoryview) -> Frame:
    """Decode bytes made by `encode_frame`; MalformedMessage on anything else."""
    buf = memoryview(bytes(data))
    if len(buf) < _PREFIX.size:
        raise MalformedMessage(f"frame too short ({len(buf)} bytes)")
    magic, version, kind, reserved, head_len = _PREFIX.unpack_from(buf)
    if magic != MAGIC:
        raise MalformedMessage(f"not a railsweep frame (magic {bytes(magic)!r})")
    if version != FRAME_VERSION:
        raise MalformedMessage(f"frame version {version} is not supported (expected "
                               f"{FRAME_VERSION})")
    if reserved != 0 or head_len > MAX_HEADER_BYTES or _PREFIX.size + head_len > len(buf):
        raise MalformedMessage("frame header length is inconsistent with the frame size")
    try:
        header = json.loads(bytes(buf[_PREFIX.size:_PREFIX.size + head_len]).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MalformedMessage(f"frame header is not UTF-8 JSON: {exc}") from None
    if not isinstance(header, dict):
        raise MalformedMessage("frame header must be a JSON object")
    specs = _parse_specs(header.pop("arrays", []))
    pos = _PREFIX.size + head_len
    pos += _pad(pos)
    arrays: dict[str, np.ndarray] = {}
    for name, dtype, shape in specs:
        count = 1
        for n in shape:
            count *= n
        size = count * dtype.itemsize
        if pos + size > len(buf):
            raise MalformedMessage(f"frame truncated in array {name!r}")
        if count == 0:
            arrays[name] = np.empty(shape, dtype=dtype)
        else:
            arrays[name] = np.frombuffer(buf, dtype=dtype, count=count,
                                         offset=pos).reshape(shape)
        pos += size + _pad(size)
    if pos != len(buf):
        raise MalformedMessage(f"frame has {len(buf) - pos} unexpected trailing bytes")
    return Frame(kind=kind, header=header, arrays=arrays)
