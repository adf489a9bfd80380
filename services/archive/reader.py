"""The MCAP archive of a study: written as results arrive, read back, recovered after a crash.

One file per study, ``<archive_dir>/<study_id>.mcap`` (the id is server-generated and checked by
`check_study_id`), in uncompressed MCAP chunks (earlier writers' zstd chunks read as well).
Archive format 3 (records.SCHEMA_VERSION, in every channel's metadata ``schema_version`` and the
header's library ``railsweep-archive/3``) has one `protobuf` channel and four `json` channels
described by `jsonschema` schemas:

========== ============================ ===============================================
topic      schema                        messages
========== ============================ ===============================================
/study     records.StudyRecord           one: the request, its resolved variants (a
                                         sweep's by content hash), plan
/chunk     chunk.proto ChunkRecord       one per accepted chunk result (each chunk once),
           (protobuf FileDescriptorSet)  arrays as packed little-endian buffers
/progress  schemas.messages.ProgressEvent progress events
/summary   schemas.messages.StudySummary one, written by `ArchiveWriter.finish`
/trial     archive_records.TrialArchive- one per finished trial of a design study
           Record
========== ============================ ===============================================

Format 2 archives (every variant document on /study) and format 1 archives (JSON /chunk records,
records.ChunkRecord) still read, replay and resume (a resume rewrites their chunks in today's
format; the /study record stays as it was); `ArchivedStudy.format_version` says which one was read.

Log and publish times are ns since the Unix epoch. The writer flushes a closed MCAP chunk after
every message, so a SIGKILL loses at most the message being written; `read_archive` recovers every
complete message of an unfinished or truncated file. MCAP cannot append to an unfinished file, so
`ArchiveWriter.resume` rewrites the recovered messages into a fresh file (temp file, then
`os.replace`) and carries on writing there.

This module is over 400 lines on purpose: the finished read, the recovery of a cut file, the
indexed read and the decoding of both chunk formats build the same ArchivedStudy and share their
damage handling; they are read best together.

Restart recipe for the coordinator::

    for study in scan_archive_dir(settings.archive):      # finished and unfinished studies
        if not study.complete:
            writer = ArchiveWriter.resume(settings.archive, study.study_id)
            planned = writer.study.study.chunk_ids      # the plan recorded at create
            todo = [c for c in planned if c not in writer.study.chunks]
"""

from __future__ import annotations

import logging
import os
import re
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np
import zstandard
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import CRCValidationError, StreamReader
from pydantic import BaseModel, ValidationError

from core.errors import DataError, RejectedError
from schemas.messages import ChunkResult, ProgressEvent, StudySummary
from services.archive.chunk_codec import ChunkDecodeError, decode_chunk
from services.archive.records import (
    JSON_CHUNKS_VERSION,
    SCHEMA_VERSION,
    TOPIC_CHUNK,
    TOPIC_INDEX,
    TOPIC_PROGRESS,
    TOPIC_STUDY,
    TOPIC_SUMMARY,
    TOPIC_TRIAL,
    ChunkRecord,
    IndexRecord,
    StudyRecord,
    StudyRecordSchema,
    TrialArchiveRecord,
    check_study_id,
    decode_array,
)

log = logging.getLogger(__name__)

SUFFIX = ".mcap"
TEMP_SUFFIX = ".mcap.rewrite"
PROFILE = "railsweep"
LIBRARY = f"railsweep-archive/{SCHEMA_VERSION}"
MAGIC = b"\x89MCAP0\r\n"
READABLE_VERSIONS = (1, 2, 3)  # archive formats this reader decodes

#: topic -> the pydantic model whose JSON schema describes it (every channel but /chunk, which
#: is protobuf in format 2; format 1 had records.ChunkRecord there)
CHANNEL_MODELS: dict[str, type[BaseModel]] = {
    TOPIC_STUDY: StudyRecordSchema,
    TOPIC_PROGRESS: ProgressEvent,
    TOPIC_SUMMARY: StudySummary,
    TOPIC_TRIAL: TrialArchiveRecord,
    TOPIC_INDEX: IndexRecord,
}


class ArchiveError(DataError):
    """A file that is not a readable railsweep archive (not MCAP, or no /study record)."""


class ArchiveFinished(RejectedError):
    """The archive was finished (it has a summary section): it cannot be written to again."""


def archive_path(archive_dir: str | os.PathLike[str], study_id: str) -> Path:
    """``<archive_dir>/<study_id>.mcap`` for a server-generated `study_id` (InvalidStudyId else)."""
    return Path(archive_dir) / f"{check_study_id(study_id)}{SUFFIX}"


# --------------------------------------------------------------------------- reading


class RawMessage(NamedTuple):
    """One complete message as stored: topic, times (ns), its bytes, its channel's message
    encoding and the archive format version its channel declares (metadata schema_version)."""

    topic: str
    log_time: int
    publish_time: int
    data: bytes
    encoding: str = "json"
    version: int = 1


def channel_version(channel: Channel) -> int:
    try:
        return int(channel.metadata.get("schema_version", "1"))
    except ValueError:
        return 0  # unknown: study_from_messages refuses it by name


class _ExactReads:
    """A read-only view of a file whose short reads return nothing.

    The mcap stream reader only raises EndOfFile on an empty read; a read cut short by a truncated
    file would otherwise surface as a struct or zstd error deep inside a record. With this wrapper
    every incomplete record ends the stream cleanly with EndOfFile.
    """

    def __init__(self, raw: IO[bytes]) -> None:
        self._raw = raw

    def read(self, size: int = -1) -> bytes:
        data = self._raw.read(size)
        if size is not None and size >= 0 and len(data) < size:
            return b""
        return data


# what a damaged (not merely truncated) record can raise while it is parsed
DAMAGE = (McapError, CRCValidationError, struct.error, zstandard.ZstdError, UnicodeDecodeError)


def _ends_with_magic(f: IO[bytes]) -> bool:
    size = f.seek(0, os.SEEK_END)
    if size < 2 * len(MAGIC):
        return False
    f.seek(size - len(MAGIC))
    return f.read(len(MAGIC)) == MAGIC


def _read_finished(f: IO[bytes]) -> list[RawMessage] | None:
    """Messages of a finished file via its summary and chunk indexes; None if it is not one."""
    if not _ends_with_magic(f):
        return None
    f.seek(0)
    try:
        reader = make_reader(f, validate_crcs=True)
        if reader.get_summary() is None:
            return None
        return [RawMessage(channel.topic, m.log_time, m.publish_time, bytes(m.data),
                           channel.message_encoding, channel_version(channel))
                for _, channel, m in reader.iter_messages(log_time_order=False)]
    except DAMAGE as exc:
        log.warning("archive summary unreadable (%s): scanning the data section instead", exc)
        return None


def _recover(f: IO[bytes]) -> list[RawMessage]:
    """Every complete message in file order, up to the end of the file or the first damage."""
    f.seek(0)
    channels: dict[int, Channel] = {}
    out: list[RawMessage] = []
    reader = StreamReader(_ExactReads(f), validate_crcs=True)  # type: ignore[arg-type]
    try:
        for record in reader.records:
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise ArchiveError(f"message on unknown channel {record.channel_id}")
                out.append(RawMessage(channel.topic, record.log_time, record.publish_time,
                                      bytes(record.data), channel.message_encoding,
                                      channel_version(channel)))
    except InvalidMagic:
        raise
    except EndOfFile:
        pass  # an unfinished or truncated file: everything complete so far is in `out`
    except DAMAGE as exc:
        log.warning("archive damaged after %d messages (%s: %s): keeping those", len(out),
                    type(exc).__name__, exc)
    return out


def read_raw(path: str | os.PathLike[str]) -> tuple[list[RawMessage], bool]:
    """(messages in file order, finished) of an archive file, finished or not.

    ArchiveError if the file is not MCAP at all.
    """
    with open(path, "rb") as f:
        try:
            finished = _read_finished(f)
            if finished is not None:
                return finished, True
            return _recover(f), False
        except InvalidMagic as exc:
            raise ArchiveError(f"{path} is not an MCAP file ({exc})") from None


@dataclass(frozen=True)
class ArchivedChunk:
    """One archived chunk result, arrays decoded (bitwise equal to what was archived)."""

    chunk_id: str
    variant_id: str
    worker_id: str
    attempt: int
    elapsed_s: float
    frequency_hz: np.ndarray
    arrays: dict[str, np.ndarray]
    log_time_ns: int

    def to_result(self, study_id: str) -> ChunkResult:
        """The bus message this chunk came from (for replay)."""
        return ChunkResult(study_id=study_id, chunk_id=self.chunk_id, worker_id=self.worker_id,
                           attempt=self.attempt, elapsed_s=self.elapsed_s,
                           arrays=dict(self.arrays))


@dataclass
class ArchivedStudy:
    """Everything an archive holds. `complete` is True when the file was finished (has a summary
    section); a study that was cancelled or failed is complete too (see `summary.status`)."""

    path: Path
    study_id: str
    study: StudyRecord
    chunks: dict[str, ArchivedChunk] = field(default_factory=dict)
    progress: list[ProgressEvent] = field(default_factory=list)
    summary: StudySummary | None = None
    trials: list[tuple[int, dict[str, Any]]] = field(default_factory=list)  # (log ns, trial)
    complete: bool = False
    message_counts: dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    #: the archive format it was written in (records.SCHEMA_VERSION of the writer)
    format_version: int = 1

    @property
    def request(self) -> dict[str, Any]:
        return self.study.request

    @property
    def variants(self) -> list[dict[str, Any]]:
        """The variant documents recorded ([] for a format-3 sweep: see `variant_count`)."""
        return self.study.variants

    @property
    def variant_count(self) -> int:
        """Number of variants of the study (a format-3 sweep records their hashes only)."""
        hashes = self.study.variant_hashes
        return len(self.study.variants) if hashes is None else len(hashes)


def decode_chunk_record(raw: RawMessage) -> ArchivedChunk:
    if raw.encoding == "protobuf":
        try:
            pb = decode_chunk(raw.data)
        except ChunkDecodeError as exc:
            raise ArchiveError(f"invalid /chunk record: {exc}") from None
        return ArchivedChunk(
            chunk_id=pb.chunk_id, variant_id=pb.variant_id, worker_id=pb.worker_id,
            attempt=pb.attempt, elapsed_s=pb.elapsed_s, frequency_hz=pb.frequency_hz,
            arrays=pb.arrays, log_time_ns=raw.log_time)
    record = ChunkRecord.model_validate_json(raw.data)
    return ArchivedChunk(
        chunk_id=record.chunk_id, variant_id=record.variant_id, worker_id=record.worker_id,
        attempt=record.attempt, elapsed_s=record.elapsed_s,
        frequency_hz=np.asarray(record.frequency_hz, dtype=np.float64),
        arrays={name: decode_array(a) for name, a in record.arrays.items()},
        log_time_ns=raw.log_time)


def chunk_id_of(raw: RawMessage) -> str:
    """The chunk id of a /chunk message of either format, without decoding its arrays."""
    return _chunk_head(raw).chunk_id


# the head the format-1 writer put first in every JSON /chunk record
_CHUNK_HEAD = re.compile(
    rb'^\{"schema_version":(\d+),"study_id":"([0-9a-f-]+)","chunk_id":"([0-9A-Za-z_-]+)",'
    rb'"variant_id":"([0-9a-f]+)","worker_id":"([0-9A-Za-z_.-]+)","attempt":(\d+),'
    rb'"elapsed_s":([-+.0-9eE]+),')


def _chunk_head(raw: RawMessage) -> ArchivedChunk:
    """A /chunk record's ids and times without its arrays (which are most of its bytes): the
    protobuf record's scalar fields, or the head the format-1 writer put first in its JSON (else
    the whole record)."""
    if raw.encoding == "protobuf":
        try:
            pb = decode_chunk(raw.data, arrays=False)
        except ChunkDecodeError as exc:
            raise ArchiveError(f"invalid /chunk record: {exc}") from None
        return ArchivedChunk(pb.chunk_id, pb.variant_id, pb.worker_id, pb.attempt, pb.elapsed_s,
                             np.empty(0), {}, raw.log_time)
    m = _CHUNK_HEAD.match(raw.data)
    if m is None or int(m[1]) != JSON_CHUNKS_VERSION:
        full = decode_chunk_record(raw)
        return ArchivedChunk(full.chunk_id, full.variant_id, full.worker_id, full.attempt,
                             full.elapsed_s, np.empty(0), {}, raw.log_time)
    return ArchivedChunk(chunk_id=m[3].decode(), variant_id=m[4].decode(),
                         worker_id=m[5].decode(), attempt=int(m[6]), elapsed_s=float(m[7]),
                         frequency_hz=np.empty(0), arrays={}, log_time_ns=raw.log_time)


def study_from_messages(path: Path, messages: Iterable[RawMessage],
                        complete: bool, *, arrays: bool = True) -> ArchivedStudy:
    """Build an ArchivedStudy from stored messages (a chunk id seen twice keeps the first).

    Without `arrays`, chunks hold their ids and times only (empty `arrays`, `frequency_hz`):
    what a coordinator needs to list a finished study, at a fraction of the time and memory."""
    study: ArchivedStudy | None = None
    counts: dict[str, int] = {}
    for raw in messages:
        counts[raw.topic] = counts.get(raw.topic, 0) + 1
        try:
            if raw.topic == TOPIC_STUDY:
                if study is None:
                    record = StudyRecord.model_validate_json(raw.data)
                    if raw.version not in READABLE_VERSIONS:
                        raise ArchiveError(
                            f"{path} is in archive format {raw.version}; this railsweep reads "
                            f"formats {', '.join(map(str, READABLE_VERSIONS))}: open it with the "
                            "railsweep that wrote it")
                    study = ArchivedStudy(path=path, study_id=record.study_id, study=record,
                                          complete=complete, start_ns=raw.log_time,
                                          format_version=raw.version)
                continue
            if study is None:
                raise ArchiveError(f"{path}: {raw.topic} message before the /study record")
            if raw.topic == TOPIC_CHUNK:
                chunk = decode_chunk_record(raw) if arrays else _chunk_head(raw)
                study.chunks.setdefault(chunk.chunk_id, chunk)
            elif raw.topic == TOPIC_PROGRESS:
                study.progress.append(ProgressEvent.model_validate_json(raw.data))
            elif raw.topic == TOPIC_SUMMARY:
                study.summary = StudySummary.model_validate_json(raw.data)
            elif raw.topic == TOPIC_INDEX:
                continue  # a digest of the other records (see read_indexed)
            elif raw.topic == TOPIC_TRIAL:
                trial = TrialArchiveRecord.model_validate_json(raw.data).trial
                if all(t["number"] != trial.get("number") for _, t in study.trials):
                    study.trials.append((raw.log_time, trial))
        except ValidationError as exc:
            raise ArchiveError(f"{path}: invalid {raw.topic} record: {exc.errors()[0]['loc']} "
                               f"{exc.errors()[0]['msg']}") from None
    if study is None:
        raise ArchiveError(f"{path} holds no /study record (not a railsweep archive, or cut "
                           "before its first chunk was flushed)")
    study.message_counts = counts
    return study


_INDEXED_TOPICS = (TOPIC_STUDY, TOPIC_INDEX, TOPIC_SUMMARY)


def read_indexed(path: str | os.PathLike[str]) -> ArchivedStudy | None:
    """A finished archive's study without its arrays, from its /study, /index and /summary
    records alone (the MCAP chunks holding chunk records are not read); None when the file is
    not finished or has no index (format 1, or finished by an older writer): read it whole."""
    path = Path(path)
    with open(path, "rb") as f:
        if not _ends_with_magic(f):
            return None
        f.seek(0)
        try:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None or TOPIC_INDEX not in {c.topic for c in
                                                     summary.channels.values()}:
                return None
            messages = [RawMessage(channel.topic, m.log_time, m.publish_time, bytes(m.data),
                                   channel.message_encoding, channel_version(channel))
                        for _, channel, m in reader.iter_messages(topics=list(_INDEXED_TOPICS),
                                                                  log_time_order=False)]
        except DAMAGE as exc:
            log.warning("archive index of %s unreadable (%s): reading it whole", path, exc)
            return None
    index = [m for m in messages if m.topic == TOPIC_INDEX]
    if not index:
        return None
    study = study_from_messages(path, [m for m in messages if m.topic != TOPIC_INDEX], True,
                                arrays=False)
    try:
        record = IndexRecord.model_validate_json(index[-1].data)
        progress = [ProgressEvent.model_validate(p) for p in record.progress]
    except ValidationError as exc:
        raise ArchiveError(f"{path}: invalid /index record: {exc.errors()[0]['loc']} "
                           f"{exc.errors()[0]['msg']}") from None
    for chunk_id, variant_id, worker_id, attempt, elapsed_s, log_time in record.chunks:
        study.chunks.setdefault(chunk_id, ArchivedChunk(
            chunk_id, variant_id, worker_id, attempt, elapsed_s, np.empty(0), {}, log_time))
    study.progress = progress
    counts = {summary.channels[c].topic: n
              for c, n in (summary.statistics.channel_message_counts.items()
                           if summary.statistics is not None else ())}
    study.message_counts = {t: n for t, n in counts.items() if n}
    return study


def read_archive(path: str | os.PathLike[str]) -> ArchivedStudy:
    """Read a finished archive, or recover every complete message of an unfinished one."""
    messages, finished = read_raw(path)
    return study_from_messages(Path(path), messages, finished)


def scan_archive_dir(archive_dir: str | os.PathLike[str], *, finished_arrays: bool = True,
                     skipped: list[tuple[Path, str]] | None = None) -> list[ArchivedStudy]:
    """Every readable archive in `archive_dir` (sorted by start time), skipping other files.

    Without `finished_arrays`, finished archives are read without their arrays: from their
    /index record when they have one (`read_indexed`: the chunk records are not read at all), else
    from every record (see `study_from_messages`); unfinished ones always with them (they are
    resumed).

    A file named ``<valid study id>.mcap`` that cannot be read is logged and skipped (and, with
    `skipped`, appended to it as (path, reason)); leftovers of an interrupted rewrite
    (``*.mcap.rewrite``) are ignored (the original is intact).
    """
    root = Path(archive_dir)
    if not root.is_dir():
        return []
    studies: list[ArchivedStudy] = []
    for path in sorted(root.glob(f"*{SUFFIX}")):
        try:
            check_study_id(path.name[: -len(SUFFIX)])
        except ValueError:
            log.debug("not an archive name, skipped: %s", path)
            continue
        try:
            study = None if finished_arrays else read_indexed(path)
            if study is None:
                messages, finished = read_raw(path)
                study = study_from_messages(path, messages, finished,
                                            arrays=finished_arrays or not finished)
        except (ArchiveError, OSError) as exc:
            log.warning("archive %s skipped: %s", path, exc)
            if skipped is not None:
                skipped.append((path, f"unreadable archive: {exc}"))
            continue
        if study.study_id != path.name[: -len(SUFFIX)]:
            log.warning("archive %s holds study %s: skipped", path, study.study_id)
            if skipped is not None:
                skipped.append((path, f"the file holds study {study.study_id}"))
            continue
        studies.append(study)
    studies.sort(key=lambda s: (s.start_ns, s.study_id))
    return studies


# --------------------------------------------------------------------------- writing


def iter_chunks_in_time_order(study: ArchivedStudy) -> Iterator[ArchivedChunk]:
    """The study's chunks in the order they were archived (by log time)."""
    return iter(sorted(study.chunks.values(), key=lambda c: c.log_time_ns))
