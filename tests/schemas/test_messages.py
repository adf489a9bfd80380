"""Bus messages: binary frames round-trip bitwise, and garbage raises MalformedMessage."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.arrays import MAGIC, MalformedMessage, decode_frame, encode_frame
from schemas.keys import InvalidKeyChunk, Keys
from schemas.messages import (
    SCHEMA_VERSION,
    CancelNotice,
    ChunkResult,
    ChunkTask,
    IdleReply,
    ProgressEvent,
    StudySummary,
    WorkRequest,
    decode_message,
)


def _result() -> ChunkResult:
    rng = np.random.default_rng(7)
    z = rng.standard_normal((5, 3)) + 1j * rng.standard_normal((5, 3))
    return ChunkResult(study_id="ab" * 16, chunk_id="c1", worker_id="w1", attempt=2, elapsed_s=0.5,
                       arrays={"transfer_receptance": z, "decay": np.array([np.nan, np.inf, -0.0]),
                               "unreliable": np.array([True, False]),
                               "empty": np.empty((0, 4))})


def test_chunk_result_round_trips_bitwise() -> None:
    msg = _result()
    back = ChunkResult.from_bytes(msg.to_bytes())
    assert back.study_id == msg.study_id and back.attempt == 2 and back.error is None
    assert set(back.arrays) == set(msg.arrays)
    for name, arr in msg.arrays.items():
        got = back.arrays[name]
        assert got.dtype == arr.dtype and got.shape == arr.shape
        assert got.tobytes() == arr.tobytes()


def test_chunk_task_round_trips() -> None:
    f = np.linspace(10.0, 5000.0, 37)
    msg = ChunkTask(study_id="s1", chunk_id="c1", lease_seconds=30, variant={"track": {"x": 1}},
                    options={"forces": True}, frequency_hz=f)
    back = decode_message(msg.to_bytes())
    assert isinstance(back, ChunkTask)
    assert back.variant == {"track": {"x": 1}} and back.options == {"forces": True}
    assert back.frequency_hz.tobytes() == f.tobytes()


@pytest.mark.parametrize("msg", [
    WorkRequest(worker_id="w", capacity=2, held=["a"]),
    IdleReply(waited_s=1.5),
    ProgressEvent(study_id="s", chunks_done=1, chunks_total=4, eta_seconds=3.0),
    StudySummary(study_id="s", status="failed", chunks_done=1, chunks_total=4, error="boom"),
    CancelNotice(study_id="s"),
    ChunkResult(study_id="s", chunk_id="c", worker_id="w", error="rail.area must be positive"),
], ids=lambda m: type(m).__name__)
def test_scalar_messages_round_trip(msg) -> None:
    assert decode_message(msg.to_bytes()).model_dump() == msg.model_dump()


def test_frame_is_compact() -> None:
    f = np.zeros(1000)
    assert len(encode_frame(1, {}, {"f": f})) < 8000 + 64


def test_from_bytes_refuses_another_kind() -> None:
    with pytest.raises(MalformedMessage, match="expected a ChunkTask"):
        ChunkTask.from_bytes(IdleReply().to_bytes())


def test_other_schema_version_is_refused() -> None:
    data = encode_frame(3, {"schema_version": SCHEMA_VERSION + 1, "waited_s": 0.0})
    with pytest.raises(MalformedMessage, match="schema_version"):
        decode_message(data)


def test_unknown_kind_is_refused() -> None:
    with pytest.raises(MalformedMessage, match="unknown message kind"):
        decode_message(encode_frame(200, {"schema_version": SCHEMA_VERSION}))


def test_invalid_fields_are_refused() -> None:
    data = encode_frame(1, {"schema_version": SCHEMA_VERSION, "worker_id": "w", "capacity": 0})
    with pytest.raises(MalformedMessage, match="WorkRequest"):
        decode_message(data)


@pytest.mark.parametrize("data", [
    b"", b"RSWB", b"hello world, not a frame", MAGIC + bytes([9, 1, 0, 0, 0, 0, 0, 0]),
    struct.pack("<4sBBHI", MAGIC, 1, 1, 0, 1 << 30),
    struct.pack("<4sBBHI", MAGIC, 1, 1, 0, 2) + b"[]" + b"\0" * 2,
    struct.pack("<4sBBHI", MAGIC, 1, 1, 0, 3) + b"\xff\xfe{" + b"\0",
], ids=["empty", "magic-only", "text", "version", "huge-header", "not-object", "not-utf8"])
def test_garbage_raises_malformed(data: bytes) -> None:
    with pytest.raises(MalformedMessage):
        decode_message(data)


def test_truncated_and_padded_frames_are_refused() -> None:
    data = _result().to_bytes()
    for cut in (len(data) - 1, len(data) - 8, len(data) // 2, 20):
        with pytest.raises(MalformedMessage):
            decode_frame(data[:cut])
    with pytest.raises(MalformedMessage, match="trailing"):
        decode_frame(data + b"\0" * 8)


def test_malformed_is_a_value_error() -> None:
    assert issubclass(MalformedMessage, ValueError)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_raise_anything_but_malformed(data: bytes) -> None:
    try:
        decode_message(data)
    except MalformedMessage:
        pass


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=1, max_size=64), st.integers(min_value=0))
def test_corrupted_frames_raise_only_malformed(noise: bytes, where: int) -> None:
    data = bytearray(_result().to_bytes())
    pos = where % len(data)
    data[pos:pos + len(noise)] = noise
    try:
        decode_message(bytes(data))
    except MalformedMessage:
        pass


def test_keys_layout() -> None:
    keys = Keys("lab")
    assert keys.work == "railsweep/lab/work/next"
    assert keys.result("s1", "c1") == "railsweep/lab/results/s1/c1"
    assert keys.results() == "railsweep/lab/results/*/*"
    assert keys.worker("w1") == "railsweep/lab/workers/w1"
    assert keys.cancel("s1") == "railsweep/lab/control/cancel/s1"
    assert keys.parse_result("railsweep/lab/results/s1/c1") == ("s1", "c1")


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a$b", "..", "x" * 129])
def test_keys_refuse_unsafe_chunks(bad: str) -> None:
    with pytest.raises(InvalidKeyChunk):
        Keys("lab").result(bad, "c")


def test_parse_result_refuses_foreign_keys() -> None:
    with pytest.raises(InvalidKeyChunk):
        Keys("lab").parse_result("railsweep/other/results/s1/c1")
