"""Chosen chunk records of a finished archive, read by seeking: memory bounded by what is asked.

`read_archive` decodes every chunk of a study at once: ~600 bytes a point, so 600 MB for a
10^6-point study. A finished archive's summary indexes its MCAP chunks by time, and its /index
record gives every chunk record's log time (services.archive.reader.read_indexed), so the
records of a few chunk ids are found by bisection and read alone: the results of a big study are
built a batch of variants at a time (services.results.stream).
"""

from __future__ import annotations

import bisect
import io
import os
from collections.abc import Iterator, Mapping

from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex, Message
from mcap.stream_reader import breakup_chunk

from services.archive.reader import (
    DAMAGE,
    ArchivedChunk,
    ArchiveError,
    RawMessage,
    channel_version,
    chunk_id_of,
    decode_chunk_record,
)
from services.archive.records import TOPIC_CHUNK


class ChunkSeeker:
    """An open finished archive whose chunk records are read by log time (use `with`)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = path
        self._file = open(path, "rb")
        try:
            summary = make_reader(self._file, validate_crcs=True).get_summary()
        except DAMAGE as exc:
            self._file.close()
            raise ArchiveError(f"{path}: summary unreadable ({exc})") from None
        if summary is None:
            self._file.close()
            raise ArchiveError(f"{path} is not a finished archive (no summary)")
        self._channels = summary.channels
        self._indexes: list[ChunkIndex] = sorted(summary.chunk_indexes,
                                                 key=lambda c: (c.message_start_time,
                                                                c.chunk_start_offset))
        self._starts = [c.message_start_time for c in self._indexes]

    def __enter__(self) -> ChunkSeeker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    def chunks(self, wanted: Mapping[str, int]) -> Iterator[ArchivedChunk]:
        """The chunk records of `wanted` (chunk id -> its log time, ns), each once, decoded;
        ArchiveError for one that is not where the index says."""
        found: set[str] = set()
        times = set(wanted.values())
        for index in self._containing(times):
            for raw in self._messages(index):
                if raw.topic != TOPIC_CHUNK or raw.log_time not in times:
                    continue
                chunk_id = chunk_id_of(raw)
                if wanted.get(chunk_id) == raw.log_time and chunk_id not in found:
                    found.add(chunk_id)
                    yield decode_chunk_record(raw)
        lost = set(wanted) - found
        if lost:
            raise ArchiveError(f"{self.path}: {len(lost)} chunk record(s) missing where the "
                               f"index places them (e.g. {sorted(lost)[0]})")

    def _containing(self, times: set[int]) -> list[ChunkIndex]:
        """The MCAP chunks whose time range holds one of `times`, in file order."""
        out: dict[int, ChunkIndex] = {}
        for t in times:
            # every chunk starting at or before t, latest first, until one ends before t (log
            # times only grow with the file: earlier chunks end earlier)
            i = bisect.bisect_right(self._starts, t)
            while i > 0 and self._indexes[i - 1].message_end_time >= t:
                i -= 1
                out[self._indexes[i].chunk_start_offset] = self._indexes[i]
        return [out[k] for k in sorted(out)]

    def _messages(self, index: ChunkIndex) -> Iterator[RawMessage]:
        try:
            self._file.seek(index.chunk_start_offset + 1 + 8, io.SEEK_SET)  # opcode, length
            chunk = Chunk.read(ReadDataStream(self._file))
            records = list(breakup_chunk(chunk, validate_crc=True))
        except DAMAGE as exc:
            raise ArchiveError(f"{self.path}: MCAP chunk at {index.chunk_start_offset} "
                               f"unreadable ({exc})") from None
        for record in records:
            if isinstance(record, Message):
                channel = self._channels[record.channel_id]
                yield RawMessage(channel.topic, record.log_time, record.publish_time,
                                 bytes(record.data), channel.message_encoding,
                                 channel_version(channel))
