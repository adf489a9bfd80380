"""What the coordinator keeps of chunk arrays: those of studies in flight against one memory
budget (`HeldArrays`), and the last finished archives read back (`ArchiveCache`)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from services.archive.reader import ArchivedStudy, ArchiveError, archive_path, read_archive
from services.coordinator.errors import ArchiveUnavailable
from services.coordinator.study import Study


class HeldArrays:
    """Accepted chunks whose arrays a study in flight still holds, oldest first, with their
    sizes (bytes) and the event after which each is on disk. Changed under the registry's lock."""

    def __init__(self) -> None:
        self.chunks: OrderedDict[tuple[str, str], tuple[int, int]] = OrderedDict()
        self.bytes = 0

    def __len__(self) -> int:
        return len(self.chunks)

    def hold(self, study_id: str, chunk_id: str, arrays: Mapping[str, np.ndarray],
             event_id: int) -> None:
        """Count a just accepted chunk's arrays."""
        size = sum(int(a.nbytes) for a in arrays.values())
        self.chunks[(study_id, chunk_id)] = (size, event_id)
        self.bytes += size

    def trim(self, studies: Mapping[str, Study], budget: int) -> None:
        """Drop the oldest held arrays over `budget` bytes if they are on disk (their event is
        archived); those of studies that ended are dropped whatever the budget."""
        while self.chunks:
            (study_id, chunk_id), (size, event_id) = next(iter(self.chunks.items()))
            study = studies.get(study_id)
            if study is not None and not study.released and \
                    study.results.get(chunk_id) is not None:
                if self.bytes <= budget or event_id > study.archived_id:
                    break
                study.results[chunk_id] = None
            del self.chunks[(study_id, chunk_id)]
            self.bytes -= size


class ArchiveCache:
    """Finished studies' archives read back from `archive_dir`, the last `size` kept."""

    def __init__(self, archive_dir: Path, size: int) -> None:
        self.archive_dir = archive_dir
        self.size = size
        self._cache: OrderedDict[str, ArchivedStudy] = OrderedDict()
        self._lock = threading.Lock()

    def finished(self, study_id: str) -> ArchivedStudy:
        """A finished study's archive (ArchiveUnavailable when it cannot be read)."""
        with self._lock:
            hit = self._cache.get(study_id)
            if hit is not None:
                self._cache.move_to_end(study_id)
                return hit
        path = archive_path(self.archive_dir, study_id)
        try:
            archived = read_archive(path)
        except (ArchiveError, OSError) as exc:
            raise unreadable(study_id, path, exc) from exc
        with self._lock:
            self._cache[study_id] = archived
            while len(self._cache) > self.size:
                self._cache.popitem(last=False)
        return archived

    def in_flight(self, study_id: str) -> ArchivedStudy:
        """A study in flight's (unfinished, flushed) archive, read now, not kept."""
        try:
            return read_archive(archive_path(self.archive_dir, study_id))
        except (ArchiveError, OSError) as exc:
            raise ArchiveUnavailable(f"the archive of study {study_id} cannot be read back "
                                     f"({exc})") from exc


def unreadable(study_id: str, path: Path, exc: BaseException) -> ArchiveUnavailable:
    """The error for a finished archive that cannot be read (what the operator does about it)."""
    return ArchiveUnavailable(f"the finished archive of study {study_id} cannot be read ({exc}); "
                              f"restore {path} from a copy")
