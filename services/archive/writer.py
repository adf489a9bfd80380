"""Writing a study's MCAP archive: create, resume (rewrite of a recovered file), finish."""

from __future__ import annotations

import functools
import json
import logging
import os
import threading
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel

from schemas.export import json_schema_bytes
from schemas.messages import ChunkResult, ProgressEvent, StudySummary
from schemas.sweep import SweepVariants
from services.archive import chunk_codec
from services.archive.reader import (
    CHANNEL_MODELS,
    LIBRARY,
    PROFILE,
    SUFFIX,
    TEMP_SUFFIX,
    ArchivedStudy,
    ArchiveError,
    ArchiveFinished,
    archive_path,
    chunk_id_of,
    read_raw,
    study_from_messages,
)
from services.archive.records import (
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
    TrialArchiveRecord,
)

log = logging.getLogger(__name__)

#: MCAP chunk compression: none. The chunk records are float64 arrays, which zstd shrank by 13 %
#: (224.9 -> 195.7 MB for benchmarks/sweep.py's 393,216 points) for 1.9 ms of CPU per chunk, a
#: third of the coordinator's; without it benchmarks/capacity.py accepts 286 results/s, not 174.
#: Readers decode compressed chunks as well (archives written before).
COMPRESSION = CompressionType.NONE


def _schema_name(model: type[BaseModel]) -> str:
    return str(model.model_config.get("title") or model.__name__)


@functools.cache
def _json_schema(model: type[BaseModel]) -> bytes:
    """The channel schema of a (fixed) model (schemas.export, the one JSON Schema export);
    cached: building it is most of a submission's cost."""
    return json_schema_bytes(model)


def _dump(payload: Mapping[str, Any]) -> bytes:
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class ArchiveWriter:
    """Writes one study's archive incrementally; thread-safe; one writer per file.

    Use `create` for a new study and `resume` for an unfinished archive; `with` closes the file
    (without finishing it, if `finish` was not called: the archive stays resumable).
    """

    def __init__(self, path: Path, study_id: str, *, fsync: bool = False) -> None:
        self.path = path
        self.study_id = study_id
        self._fsync = fsync
        #: when True, writes wait for `commit()` (the coordinator's archive thread calls it for a
        #: group of writes, bounded in time); when False each write flushes at once
        self.group_commit = False
        self._dirty = False
        self._lock = threading.Lock()
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._chunk_ids: set[str] = set()
        # what the /index record will list: per chunk its head, and every progress record
        self._heads: list[tuple[str, str, str, int, float, int]] = []
        self._progress: list[dict[str, Any]] = []
        self._last_ns = 0
        self.finished = False
        self.study: ArchivedStudy | None = None

    # ----- construction

    @classmethod
    def create(cls, archive_dir: str | os.PathLike[str], study_id: str,
               request: BaseModel | Mapping[str, Any],
               variants: Iterable[BaseModel | Mapping[str, Any]],
               chunk_ids: Iterable[str] | None = None, *, meta: Mapping[str, Any] | None = None,
               fsync: bool = False) -> ArchiveWriter:
        """Start the archive of a new study and write its /study record.

        `request` and `variants` are the StudyRequest and its resolved Variants (models or their
        JSON; a sweep's SweepVariants are recorded by their content hashes); `chunk_ids` the
        planned chunks (what a resume compares with); `meta` free JSON.

        FileExistsError if the study already has an archive (use `resume`); on any other
        OSError (disk full, quota) the file is removed again.
        """
        path = archive_path(archive_dir, study_id)
        path.parent.mkdir(parents=True, exist_ok=True)
        sweep = variants if isinstance(variants, SweepVariants) else None
        record = StudyRecord(
            study_id=study_id,
            request=_as_json(request),
            variants=[] if sweep is not None else [_as_json(v) for v in variants],
            variant_hashes=None if sweep is None else list(sweep.content_hashes),
            chunk_ids=list(chunk_ids) if chunk_ids is not None else None,
            meta=_as_json(meta or {}))
        self = cls(path, study_id, fsync=fsync)
        f = open(path, "xb")
        try:
            self._open(f)
            now = self._now()
            self._add(TOPIC_STUDY, _dump(record.model_dump(mode="json")), now, now)
        except BaseException:
            # a disk that refuses the first bytes must not leave an empty or partial file
            self._file = self._writer = None
            try:
                f.close()  # flushes what is buffered: may fail the same way
            except OSError:
                pass
            finally:
                path.unlink(missing_ok=True)
            raise
        self.study = ArchivedStudy(path=path, study_id=study_id, study=record, start_ns=now)
        log.info("archive %s: created", study_id)
        return self

    @classmethod
    def resume(cls, archive_dir: str | os.PathLike[str], study_id: str, *,
               fsync: bool = False) -> ArchiveWriter:
        """Reopen an unfinished archive: recover its complete messages into a fresh file.

        The rewrite goes to a temp file replaced atomically over the original, so a crash during
        the rewrite leaves the original as it was. Each chunk is kept once; format-1 JSON chunk
        records are rewritten as protobuf ones (arrays bitwise the same). `.study` holds what
        was recovered. ArchiveFinished if the archive was finished; FileNotFoundError if absent.
        """
        path = archive_path(archive_dir, study_id)
        messages, finished = read_raw(path)
        if finished:
            raise ArchiveFinished(f"archive of study {study_id} is finished; it cannot be resumed")
        recovered = study_from_messages(path, messages, complete=False)
        if recovered.study_id != study_id:
            raise ArchiveError(f"{path} holds study {recovered.study_id}, not {study_id}")
        temp = path.with_name(path.name[: -len(SUFFIX)] + TEMP_SUFFIX)
        self = cls(path, study_id, fsync=fsync)
        self._open(open(temp, "wb"))
        kept = 0
        seen_study = False
        for raw in messages:
            if raw.topic == TOPIC_STUDY:
                if seen_study:
                    continue
                seen_study = True
            elif raw.topic == TOPIC_CHUNK:
                chunk_id = chunk_id_of(raw)
                if chunk_id in self._chunk_ids:
                    continue
                self._chunk_ids.add(chunk_id)
                if raw.encoding != "protobuf":
                    raw = raw._replace(data=_json_chunk_as_protobuf(raw.data))
            elif raw.topic in (TOPIC_SUMMARY, TOPIC_INDEX):
                continue  # a summary and its index belong only in a finished file
            self._add(raw.topic, raw.data, raw.log_time, raw.publish_time, flush=False)
            kept += 1
        self._flush(sync=True)
        os.replace(temp, path)
        _fsync_dir(path.parent)
        recovered.summary = None
        self.study = recovered
        self._heads = [(c.chunk_id, c.variant_id, c.worker_id, c.attempt, c.elapsed_s,
                        c.log_time_ns) for c in sorted(recovered.chunks.values(),
                                                        key=lambda c: c.log_time_ns)]
        self._progress = [p.model_dump(mode="json") for p in recovered.progress]
        log.info("archive %s: resumed with %d chunks (%d messages kept of %d)", study_id,
                 len(self._chunk_ids), kept, len(messages))
        return self

    # ----- writing

    @property
    def chunk_ids(self) -> frozenset[str]:
        """Chunk ids in the archive so far."""
        return frozenset(self._chunk_ids)

    def write_chunk(self, result: ChunkResult, variant_id: str,
                    frequency_hz: Any | None = None) -> bool:
        """Archive one accepted chunk result and flush; False (nothing written) if already there.

        The record is chunk.proto's ChunkRecord built from the arrays' buffers (no float becomes
        a Python object). `frequency_hz` (Hz) defaults to the result's ``frequency_hz`` array.
        ValueError for a result of another study or one that carries an error instead of arrays.
        """
        if result.study_id != self.study_id:
            raise ValueError(f"chunk {result.chunk_id} belongs to study {result.study_id}, "
                             f"not {self.study_id}")
        if result.error is not None:
            raise ValueError(f"chunk {result.chunk_id} failed ({result.error}): only results "
                             "are archived")
        freq = result.arrays.get("frequency_hz") if frequency_hz is None else frequency_hz
        if freq is None:
            raise ValueError(f"chunk {result.chunk_id}: no frequency_hz given or in its arrays")
        data = chunk_codec.encode_chunk(
            study_id=result.study_id, chunk_id=result.chunk_id, variant_id=variant_id,
            worker_id=result.worker_id, attempt=result.attempt, elapsed_s=result.elapsed_s,
            frequency_hz=freq, arrays=result.arrays)
        with self._lock:
            if result.chunk_id in self._chunk_ids:
                log.debug("archive %s: chunk %s already archived", self.study_id,
                          result.chunk_id)
                return False
            now = self._now()
            self._add(TOPIC_CHUNK, data, now, now)
            self._chunk_ids.add(result.chunk_id)
            self._heads.append((result.chunk_id, variant_id, result.worker_id, result.attempt,
                                float(result.elapsed_s), now))
        return True

    def write_trial(self, trial: Mapping[str, Any]) -> None:
        """Archive one finished trial of a design study (TrialRecord.to_json()) and flush."""
        data = _dump(TrialArchiveRecord(study_id=self.study_id, trial=dict(trial))
                     .model_dump(mode="json"))
        with self._lock:
            now = self._now()
            self._add(TOPIC_TRIAL, data, now, now)

    def write_progress(self, event: ProgressEvent) -> None:
        """Archive one progress event and flush."""
        data = event.model_dump_json().encode()
        with self._lock:
            now = self._now()
            self._add(TOPIC_PROGRESS, data, now, now)
            self._progress.append(event.model_dump(mode="json"))

    def finish(self, summary: StudySummary) -> None:
        """Write the /index and /summary records, the MCAP summary section, and close the file.

        The index and summary go in an MCAP chunk of their own (the open one is flushed
        first), so a restart reads them without the chunk records (reader.read_indexed)."""
        data = summary.model_dump_json().encode()
        with self._lock:
            writer, f = self._require_open()
            if self._dirty:
                self._flush(sync=False)
            index = IndexRecord(study_id=self.study_id, chunks=self._heads,
                                progress=self._progress)
            now = self._now()
            self._add(TOPIC_INDEX, _dump(index.model_dump(mode="json")), now, now, flush=False)
            self._add(TOPIC_SUMMARY, data, now, now, flush=False)
            writer.finish()
            f.flush()
            os.fsync(f.fileno())
            f.close()
            self._file = self._writer = None
            self.finished = True
        log.info("archive %s: finished (%s, %d chunks)", self.study_id, summary.status,
                 len(self._chunk_ids))

    def commit(self) -> None:
        """Flush what was written since the last flush (group commit); nothing if nothing was."""
        with self._lock:
            if self._dirty and self._file is not None:
                self._flush(sync=self._fsync)

    def close(self) -> None:
        """Close without finishing (the archive stays resumable); idempotent."""
        with self._lock:
            if self._file is None:
                return
            self._flush(sync=self._fsync)
            self._file.close()
            self._file = self._writer = None

    def __enter__(self) -> ArchiveWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----- internals

    def _open(self, f: IO[bytes]) -> None:
        writer = Writer(f, compression=COMPRESSION, chunk_size=8 * 1024 * 1024)
        writer.start(profile=PROFILE, library=LIBRARY)
        metadata = {"schema_version": str(SCHEMA_VERSION)}
        for topic, model in CHANNEL_MODELS.items():
            schema_id = writer.register_schema(name=_schema_name(model), encoding="jsonschema",
                                               data=_json_schema(model))
            self._channels[topic] = writer.register_channel(
                topic=topic, message_encoding="json", schema_id=schema_id, metadata=metadata)
        # binary chunks: Foxglove and protobuf readers decode them with the descriptor set
        schema_id = writer.register_schema(name=chunk_codec.MESSAGE, encoding="protobuf",
                                           data=chunk_codec.file_descriptor_set())
        self._channels[TOPIC_CHUNK] = writer.register_channel(
            topic=TOPIC_CHUNK, message_encoding="protobuf", schema_id=schema_id,
            metadata=metadata)
        self._file, self._writer = f, writer

    def _require_open(self) -> tuple[Writer, IO[bytes]]:
        if self._writer is None or self._file is None:
            state = "finished" if self.finished else "closed"
            raise ArchiveFinished(f"archive of study {self.study_id} is {state}")
        return self._writer, self._file

    def _now(self) -> int:
        # log times never go backwards, so replay pacing and time-ordered reads stay sane
        self._last_ns = max(time.time_ns(), self._last_ns)
        return self._last_ns

    def _add(self, topic: str, data: bytes, log_time: int, publish_time: int, *,
             flush: bool = True) -> None:
        writer, _ = self._require_open()
        self._last_ns = max(self._last_ns, log_time)
        writer.add_message(channel_id=self._channels[topic], log_time=log_time, data=data,
                           publish_time=publish_time)
        self._dirty = True
        if flush and not self.group_commit:
            self._flush(sync=self._fsync)

    def _flush(self, *, sync: bool) -> None:
        writer, f = self._require_open()
        writer.flush()  # closes the MCAP chunk: everything written so far is recoverable
        if sync:
            os.fsync(f.fileno())
        self._dirty = False


def _json_chunk_as_protobuf(data: bytes) -> bytes:
    """A format-1 JSON /chunk record as the format-2 protobuf record (same ids and arrays)."""
    from services.archive.records import decode_array

    record = ChunkRecord.model_validate_json(data)
    return chunk_codec.encode_chunk(
        study_id=record.study_id, chunk_id=record.chunk_id, variant_id=record.variant_id,
        worker_id=record.worker_id, attempt=record.attempt, elapsed_s=record.elapsed_s,
        frequency_hz=np.asarray(record.frequency_hz, dtype=np.float64),
        arrays={name: decode_array(a) for name, a in record.arrays.items()})


def _as_json(value: BaseModel | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    return json.loads(json.dumps(dict(value), allow_nan=False))
