"""A finished archive's /index: a restart reads the study, index and summary, not the chunks."""

from __future__ import annotations

import uuid
from pathlib import Path

from mcap.reader import make_reader

from services.archive.reader import (
    archive_path,
    read_archive,
    read_indexed,
    read_raw,
    scan_archive_dir,
    study_from_messages,
)
from services.archive.records import SCHEMA_VERSION
from tests.services.test_archive import write_study
from tests.services.test_archive_fixtures import V1


def heads(study) -> list[tuple]:
    return sorted((c.chunk_id, c.variant_id, c.worker_id, c.attempt, c.elapsed_s, c.log_time_ns)
                  for c in study.chunks.values())


def test_the_index_gives_what_reading_every_record_gives(tmp_path: Path) -> None:
    sid = uuid.uuid4().hex
    write_study(tmp_path, sid, 5, finish=True)
    path = archive_path(tmp_path, sid)
    messages, finished = read_raw(path)
    whole = study_from_messages(path, messages, finished, arrays=False)
    indexed = read_indexed(path)
    assert indexed is not None and indexed.complete
    assert heads(indexed) == heads(whole) and len(indexed.chunks) == 5
    assert indexed.progress == whole.progress and indexed.summary == whole.summary
    assert indexed.study == whole.study and indexed.start_ns == whole.start_ns
    assert indexed.message_counts == whole.message_counts
    assert indexed.format_version == SCHEMA_VERSION


def test_the_chunk_records_are_not_read(tmp_path: Path) -> None:
    """Damage every MCAP chunk that holds a chunk record: the indexed read does not notice."""
    sid = uuid.uuid4().hex
    write_study(tmp_path, sid, 3, finish=True)
    path = archive_path(tmp_path, sid)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk_channel = next(c.id for c in summary.channels.values() if c.topic == "/chunk")
    data = bytearray(path.read_bytes())
    damaged = 0
    for index in summary.chunk_indexes:
        if chunk_channel in index.message_index_offsets:
            middle = index.chunk_start_offset + index.chunk_length // 2
            data[middle] ^= 0xFF
            damaged += 1
    assert damaged == 3
    path.write_bytes(bytes(data))
    indexed = read_indexed(path)
    assert indexed is not None and len(indexed.chunks) == 3
    # the whole read does see the damage (it keeps what precedes it)
    assert len(read_archive(path).chunks) < 3


def test_an_archive_without_an_index_is_read_whole(tmp_path: Path) -> None:
    assert read_indexed(V1.done) is None  # format 1: no /index
    (tmp_path / V1.done.name).write_bytes(V1.done.read_bytes())
    (study,) = scan_archive_dir(tmp_path, finished_arrays=False)
    assert study.complete and len(study.chunks) == 2 and study.format_version == 1


def test_an_unfinished_archive_has_no_index(tmp_path: Path) -> None:
    sid = uuid.uuid4().hex
    write_study(tmp_path, sid, 2, finish=False)
    assert read_indexed(archive_path(tmp_path, sid)) is None
