"""The MCAP archive: bitwise round trip, the file as the mcap library sees it, truncation,
resume by rewrite, and a writer process SIGKILLed mid-study."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from schemas.export import json_schema
from schemas.messages import ChunkResult, ProgressEvent, StudySummary
from schemas.study import StudyRequest
from services.archive.reader import (
    CHANNEL_MODELS,
    ArchiveError,
    ArchiveFinished,
    archive_path,
    read_archive,
    scan_archive_dir,
)
from services.archive.records import SCHEMA_VERSION, InvalidStudyId, check_study_id
from services.archive.writer import ArchiveWriter
from tests.support.archives import chunk_as_dict

REPO = Path(__file__).resolve().parents[2]
REQUEST = StudyRequest.model_validate(
    {**json.loads((REPO / "examples" / "small.json").read_text()), "name": "archive test"})
VARIANTS = REQUEST.resolve()


def new_id() -> str:
    return uuid.uuid4().hex


def chunk_arrays(seed: int, nf: int = 16) -> dict[str, np.ndarray]:
    """Arrays shaped like a solver response, with awkward values (nan, inf, -0.0, subnormals)."""
    rng = np.random.default_rng(seed)
    decay = rng.normal(size=nf) * 10.0
    decay[:4] = [np.nan, np.inf, -np.inf, -0.0]
    decay[4] = 5e-324
    return {
        "frequency_hz": np.sort(rng.uniform(50.0, 5000.0, nf)),
        "point_receptance": (rng.normal(size=nf) + 1j * rng.normal(size=nf)) * 1e-9,
        "transfer_receptance": (rng.normal(size=(nf, 3)) - 1j * rng.normal(size=(nf, 3))) / 3e8,
        "decay_rate_5span": decay,
        "decay_rate_unreliable": rng.random(nf) < 0.3,
        "pad_count": np.arange(nf, dtype=np.int64),
        "energy_rail": rng.random(nf) ** 7,
    }


def result(study_id: str, chunk_id: str, seed: int) -> ChunkResult:
    return ChunkResult(study_id=study_id, chunk_id=chunk_id, worker_id="w1", attempt=2,
                       elapsed_s=0.125, arrays=chunk_arrays(seed))


def chunk_record_ends(data: bytes) -> list[int]:
    """Byte offsets where each MCAP Chunk record of a file ends (records: opcode, u64 length)."""
    ends, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        pos += 9 + length
        if opcode == 0x06:
            ends.append(pos)
        if opcode == 0x0F:  # data end: the summary section follows
            break
    return ends


def assert_bitwise(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()


def write_study(archive_dir: Path, study_id: str, n_chunks: int, *, finish: bool) -> list[int]:
    """Write `n_chunks` chunks (ids c0..); return the file size after each flush (study first)."""
    sizes = []
    ids = [f"c{i}" for i in range(n_chunks)]
    with ArchiveWriter.create(archive_dir, study_id, REQUEST, VARIANTS, ids) as writer:
        sizes.append(writer.path.stat().st_size)
        for i, chunk_id in enumerate(ids):
            writer.write_chunk(result(study_id, chunk_id, i), variant_id=f"v{i % 2}")
            sizes.append(writer.path.stat().st_size)
            writer.write_progress(ProgressEvent(study_id=study_id, chunks_done=i + 1,
                                                chunks_total=n_chunks))
            sizes.append(writer.path.stat().st_size)
        if finish:
            writer.finish(StudySummary(study_id=study_id, status="done", chunks_done=n_chunks,
                                       chunks_total=n_chunks, elapsed_s=1.5))
    return sizes


# --------------------------------------------------------------------------- round trip


def test_arrays_read_back_bitwise(tmp_path: Path) -> None:
    sid = new_id()
    write_study(tmp_path, sid, 3, finish=True)
    study = read_archive(archive_path(tmp_path, sid))
    assert study.complete and study.study_id == sid
    assert study.request == REQUEST.model_dump(mode="json")
    assert [StudyRequest.model_validate(study.request).resolve()[i] for i in range(2)] == VARIANTS
    assert study.variants == [v.model_dump(mode="json") for v in VARIANTS]
    assert sorted(study.chunks) == ["c0", "c1", "c2"]
    for i in range(3):
        chunk = study.chunks[f"c{i}"]
        expected = chunk_arrays(i)
        assert chunk.arrays.keys() == expected.keys()
        for name, arr in expected.items():
            assert_bitwise(chunk.arrays[name], arr)
        assert_bitwise(chunk.frequency_hz, expected["frequency_hz"])
        assert (chunk.variant_id, chunk.worker_id, chunk.attempt, chunk.elapsed_s) == \
            (f"v{i % 2}", "w1", 2, 0.125)
    assert [p.chunks_done for p in study.progress] == [1, 2, 3]
    assert study.summary is not None and study.summary.status == "done"
    assert study.summary.elapsed_s == 1.5


def test_to_result_rebuilds_the_bus_message(tmp_path: Path) -> None:
    sid = new_id()
    write_study(tmp_path, sid, 1, finish=False)
    original = result(sid, "c0", 0)
    rebuilt = read_archive(archive_path(tmp_path, sid)).chunks["c0"].to_result(sid)
    assert rebuilt.model_dump(exclude={"arrays"}) == original.model_dump(exclude={"arrays"})
    for name, arr in original.arrays.items():
        assert_bitwise(rebuilt.arrays[name], arr)


def test_mcap_reader_sees_schemas_channels_counts_and_summary(tmp_path: Path) -> None:
    sid = new_id()
    before = time.time_ns()
    write_study(tmp_path, sid, 4, finish=True)
    after = time.time_ns()
    with open(archive_path(tmp_path, sid), "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert reader.get_header().profile == "railsweep"
        schemas = {s.id: s for s in summary.schemas.values()}
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(CHANNEL_MODELS) | {"/chunk"}
        for topic, channel in channels.items():
            schema = schemas[channel.schema_id]
            assert channel.metadata == {"schema_version": str(SCHEMA_VERSION)}
            if topic == "/chunk":  # binary records, described by chunk.proto's descriptor set
                assert (channel.message_encoding, schema.encoding) == ("protobuf", "protobuf")
                assert schema.name == "railsweep.archive.v2.ChunkRecord"
                continue
            assert channel.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            model = CHANNEL_MODELS[topic]
            assert schema.name == model.__name__.removesuffix("Schema")
            assert json.loads(schema.data) == json_schema(model, mode="serialization")
            assert json.loads(schema.data)["type"] == "object"
        counts = {summary.channels[cid].topic: n
                  for cid, n in summary.statistics.channel_message_counts.items()}
        assert counts == {"/study": 1, "/chunk": 4, "/progress": 4, "/index": 1, "/summary": 1}
        assert summary.chunk_indexes and all(ci.compression == ""  # floats hardly compress
                                             for ci in summary.chunk_indexes)
        # one MCAP chunk per flushed message (index and summary share the last): a crash loses
        # at most the message in flight
        assert len(summary.chunk_indexes) == 10
        seen = 0
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            if channel.topic == "/chunk":  # google.protobuf decodes it from the schema alone
                record = chunk_as_dict(schema, message.data)
                assert record["study_id"] == sid and record["arrays"]
            else:
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            assert before <= message.log_time <= after  # ns since the epoch
            seen += 1
        assert seen == 11


def test_study_ids_must_be_server_generated(tmp_path: Path) -> None:
    for good in ("0123abcd", uuid.uuid4().hex, str(uuid.uuid4()), "f" * 64):
        assert check_study_id(good) == good
    for bad in ("", "../etc/passwd", "abc", "ABCDEF12", "g" * 8, "f" * 65, "abcdef12.mcap",
                "abcdef12/", " abcdef12", "abcdef12\n", str(uuid.uuid4()).upper()):
        with pytest.raises(InvalidStudyId):
            ArchiveWriter.create(tmp_path, bad, REQUEST, VARIANTS)
    assert list(tmp_path.iterdir()) == []


def test_create_refuses_an_existing_archive(tmp_path: Path) -> None:
    sid = new_id()
    write_study(tmp_path, sid, 1, finish=False)
    with pytest.raises(FileExistsError):
        ArchiveWriter.create(tmp_path, sid, REQUEST, VARIANTS)
    assert sorted(read_archive(archive_path(tmp_path, sid)).chunks) == ["c0"]


def test_write_chunk_refuses_other_studies_and_failed_chunks(tmp_path: Path) -> None:
    sid = new_id()
    with ArchiveWriter.create(tmp_path, sid, REQUEST, VARIANTS) as writer:
        with pytest.raises(ValueError, match="belongs to study"):
            writer.write_chunk(result(new_id(), "c0", 0), "v0")
        failed = ChunkResult(study_id=sid, chunk_id="c0", worker_id="w", error="singular")
        with pytest.raises(ValueError, match="only results"):
            writer.write_chunk(failed, "v0")
        assert writer.write_chunk(result(sid, "c0", 0), "v0") is True
        assert writer.write_chunk(result(sid, "c0", 1), "v0") is False
    assert read_archive(writer.path).message_counts["/chunk"] == 1


def test_finished_archive_cannot_be_written_or_resumed(tmp_path: Path) -> None:
    sid = new_id()
    writer = ArchiveWriter.create(tmp_path, sid, REQUEST, VARIANTS)
    writer.finish(StudySummary(study_id=sid, status="cancelled", chunks_done=0, chunks_total=2))
    with pytest.raises(ArchiveFinished):
        writer.write_chunk(result(sid, "c0", 0), "v0")
    with pytest.raises(ArchiveFinished):
        ArchiveWriter.resume(tmp_path, sid)
    study = read_archive(writer.path)
    assert study.complete and study.summary is not None and study.summary.status == "cancelled"


# --------------------------------------------------------------------------- recovery


def test_unfinished_archive_is_read_without_its_summary(tmp_path: Path) -> None:
    sid = new_id()
    write_study(tmp_path, sid, 3, finish=False)
    study = read_archive(archive_path(tmp_path, sid))
    assert not study.complete and study.summary is None
    assert sorted(study.chunks) == ["c0", "c1", "c2"]
    assert study.study.chunk_ids == ["c0", "c1", "c2"]  # the plan recorded at create


@pytest.mark.parametrize("finish", [False, True], ids=["unfinished", "finished"])
def test_truncated_archive_recovers_every_complete_chunk(tmp_path: Path, finish: bool) -> None:
    sid = new_id()
    n = 6
    sizes = write_study(tmp_path, sid, n, finish=finish)
    data = archive_path(tmp_path, sid).read_bytes()
    # where each /chunk message's MCAP chunk ends (the study's comes first, then chunk and
    # progress alternate), and a spread of offsets between them
    chunk_ends = chunk_record_ends(data)[1::2][:n]
    assert len(chunk_ends) == n and chunk_ends[-1] <= sizes[-2]
    offsets = sorted({*range(sizes[0], len(data), max(len(data) // 60, 1)),
                      *chunk_ends, *(e - 1 for e in chunk_ends), *(e + 1 for e in chunk_ends),
                      len(data) - 1})
    cut_dir = tmp_path / "cut"
    cut_dir.mkdir()
    previous = 0
    for offset in offsets:
        cut = cut_dir / f"{sid}.mcap"
        cut.write_bytes(data[:offset])
        study = read_archive(cut)
        got = len(study.chunks)
        expected = sum(end <= offset for end in chunk_ends)
        assert got == expected, f"cut at {offset} of {len(data)}"
        assert got >= previous
        previous = got
        assert not study.complete
        for chunk_id, chunk in study.chunks.items():
            assert_bitwise(chunk.arrays["point_receptance"],
                           chunk_arrays(int(chunk_id[1:]))["point_receptance"])
    assert previous == n


@pytest.mark.parametrize("offset", [0, 5, 8, 20], ids=lambda o: f"cut{o}")
def test_archive_cut_before_its_study_record_is_an_archive_error(tmp_path: Path,
                                                                  offset: int) -> None:
    sid = new_id()
    sizes = write_study(tmp_path, sid, 1, finish=False)
    assert offset < sizes[0]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(archive_path(tmp_path, sid).read_bytes()[:offset])
    with pytest.raises(ArchiveError):
        read_archive(cut)


def test_non_mcap_file_is_an_archive_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all, just text\n" * 4)
    with pytest.raises(ArchiveError, match="not an MCAP file"):
        read_archive(junk)


@pytest.mark.parametrize("finish", [False, True], ids=["unfinished", "finished"])
def test_damaged_chunk_keeps_the_chunks_before_it(tmp_path: Path, finish: bool) -> None:
    sid = new_id()
    write_study(tmp_path, sid, 4, finish=finish)
    path = archive_path(tmp_path, sid)
    original = path.read_bytes()
    ends = chunk_record_ends(original)
    start, end = ends[4], ends[5]  # the MCAP chunk (record) holding chunk c2
    for offset in range(start + 1, end, max((end - start) // 40, 1)):
        data = bytearray(original)
        data[offset] ^= 0xFF
        path.write_bytes(bytes(data))
        study = read_archive(path)  # never raises: damage ends the readable part
        assert sorted(study.chunks) in (["c0", "c1"], ["c0", "c1", "c2", "c3"]), offset
        if len(study.chunks) == 2:
            assert not study.complete
        for chunk_id, chunk in study.chunks.items():
            assert_bitwise(chunk.arrays["point_receptance"],
                           chunk_arrays(int(chunk_id[1:]))["point_receptance"])


# --------------------------------------------------------------------------- resume


def test_resume_rewrites_each_chunk_once_and_continues(tmp_path: Path) -> None:
    sid = new_id()
    sizes = write_study(tmp_path, sid, 3, finish=False)
    path = archive_path(tmp_path, sid)
    # cut mid-way through the third chunk's MCAP chunk, as a SIGKILL during its write would
    chunk_ends = sizes[1::2]
    path.write_bytes(path.read_bytes()[: (chunk_ends[1] + chunk_ends[2]) // 2])
    writer = ArchiveWriter.resume(tmp_path, sid)
    assert writer.study is not None and sorted(writer.study.chunks) == ["c0", "c1"]
    assert writer.study.study.chunk_ids == ["c0", "c1", "c2"]
    assert writer.write_chunk(result(sid, "c1", 1), "v1") is False  # a late duplicate
    assert writer.write_chunk(result(sid, "c2", 2), "v0") is True
    writer.finish(StudySummary(study_id=sid, status="done", chunks_done=3, chunks_total=3))
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temp file left
    study = read_archive(path)
    assert study.complete and study.message_counts["/chunk"] == 3
    for i in range(3):
        for name, arr in chunk_arrays(i).items():
            assert_bitwise(study.chunks[f"c{i}"].arrays[name], arr)
    assert [p.chunks_done for p in study.progress] == [1, 2]


def test_resume_keeps_original_log_times(tmp_path: Path) -> None:
    sid = new_id()
    write_study(tmp_path, sid, 2, finish=False)
    before = read_archive(archive_path(tmp_path, sid))
    ArchiveWriter.resume(tmp_path, sid).close()
    after = read_archive(archive_path(tmp_path, sid))
    assert {k: c.log_time_ns for k, c in after.chunks.items()} == \
        {k: c.log_time_ns for k, c in before.chunks.items()}
    assert after.start_ns == before.start_ns


def test_resume_twice_after_crash_during_rewrite(tmp_path: Path) -> None:
    sid = new_id()
    write_study(tmp_path, sid, 2, finish=False)
    path = archive_path(tmp_path, sid)
    # a crash while rewriting leaves a temp file beside the intact original
    (tmp_path / f"{sid}.mcap.rewrite").write_bytes(path.read_bytes()[:100])
    writer = ArchiveWriter.resume(tmp_path, sid)
    writer.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
    assert sorted(read_archive(path).chunks) == ["c0", "c1"]


def test_scan_archive_dir_lists_studies_and_skips_other_files(tmp_path: Path) -> None:
    done, running = new_id(), new_id()
    write_study(tmp_path, done, 2, finish=True)
    write_study(tmp_path, running, 1, finish=False)
    (tmp_path / "notes.mcap").write_bytes(b"x")
    (tmp_path / f"{new_id()}.mcap").write_bytes(b"garbage, not mcap")
    (tmp_path / f"{new_id()}.mcap.rewrite").write_bytes(b"")
    shutil.copy(archive_path(tmp_path, done), tmp_path / f"{new_id()}.mcap")  # mismatched id
    studies = scan_archive_dir(tmp_path)
    assert [(s.study_id, s.complete, len(s.chunks)) for s in studies] == \
        [(done, True, 2), (running, False, 1)]
    assert scan_archive_dir(tmp_path / "absent") == []


# --------------------------------------------------------------------------- crash


_CHILD = """
import sys, numpy as np
from schemas.messages import ChunkResult, ProgressEvent
from services.archive.writer import ArchiveWriter
archive_dir, sid = sys.argv[1], sys.argv[2]
writer = ArchiveWriter.create(archive_dir, sid, {"name": "crash"}, [{"id": "v0"}])
rng = np.random.default_rng(7)
i = 0
while True:
    arrays = {"frequency_hz": np.linspace(1.0, 2.0, 400),
              "point_receptance": rng.normal(size=400) + 1j * rng.normal(size=400)}
    writer.write_chunk(ChunkResult(study_id=sid, chunk_id=f"c{i}", worker_id="w",
                                   arrays=arrays), "v0")
    writer.write_progress(ProgressEvent(study_id=sid, chunks_done=i + 1, chunks_total=10**6))
    print(i + 1, flush=True)
    i += 1
"""


def test_sigkilled_writer_process_leaves_a_readable_resumable_archive(tmp_path: Path) -> None:
    sid = new_id()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(tmp_path), sid], cwd=REPO,
                            env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        reported = 0
        for line in proc.stdout:
            reported = int(line)
            if reported >= 25:
                break
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=30)
        if proc.stdout is not None:
            proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    study = read_archive(archive_path(tmp_path, sid))
    assert not study.complete
    # everything the child reported flushed is there, and nothing is duplicated
    assert len(study.chunks) >= reported
    assert sorted(study.chunks, key=lambda c: int(c[1:])) == \
        [f"c{i}" for i in range(len(study.chunks))]
    writer = ArchiveWriter.resume(tmp_path, sid)
    writer.finish(StudySummary(study_id=sid, status="cancelled",
                               chunks_done=len(writer.chunk_ids), chunks_total=10**6))
    finished = read_archive(archive_path(tmp_path, sid))
    assert finished.complete and finished.chunks.keys() == study.chunks.keys()
