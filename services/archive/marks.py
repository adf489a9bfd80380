"""Sidecar marks next to a study's archive: ``<archive_dir>/<study_id>.cancelled``.

A cancel must survive whatever happens to the archive after it was acknowledged (a crash before
the file's end was written, a file cut short by a full disk or a copy): the coordinator writes and
fsyncs this mark before it answers, and a restart that finds it never resumes the study.
"""

from __future__ import annotations

import os
from pathlib import Path

from services.archive.records import check_study_id

CANCEL_SUFFIX = ".cancelled"


def cancel_mark_path(archive_dir: str | os.PathLike[str], study_id: str) -> Path:
    return Path(archive_dir) / f"{check_study_id(study_id)}{CANCEL_SUFFIX}"


def write_cancel_mark(archive_dir: str | os.PathLike[str], study_id: str) -> Path:
    """Write the study's cancel mark durably (file and directory fsynced); its path."""
    path = cancel_mark_path(archive_dir, study_id)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
    try:
        os.write(fd, b"cancelled\n")
        os.fsync(fd)
    finally:
        os.close(fd)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return path


def cancel_marked(archive_dir: str | os.PathLike[str], study_id: str) -> bool:
    """Whether the study was cancelled (its mark exists)."""
    return cancel_mark_path(archive_dir, study_id).is_file()
