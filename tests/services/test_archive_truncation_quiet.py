"""A cleanly truncated archive (a crash mid-write) is recovered without a "damaged" warning.

Truncation is the normal end of an unfinished file: the recovery reader must end it with
EndOfFile, quietly. Only real damage (a flipped byte) may log "archive damaged".
"""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from services.archive.reader import archive_path, read_archive, read_raw
from tests.services.test_archive import chunk_record_ends, new_id, write_study

READER_LOG = "services.archive.reader"
STRIDE = 13  # bytes between cut points inside records (a byte-by-byte sweep takes ~2 min)
EDGE = 24  # every byte this far past a record's start: opcode, length, chunk header, CRC


def record_starts(data: bytes) -> list[int]:
    """Offsets of every top-level MCAP record (opcode u8, length u64), summary section included."""
    starts, pos = [], 8
    while pos + 9 <= len(data):
        starts.append(pos)
        pos += 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
    return starts


def cut_points(data: bytes, first: int) -> list[int]:
    edges = {o for s in record_starts(data) for o in range(s - 2, s + EDGE)}
    return sorted(o for o in {*range(first, len(data), STRIDE), *edges} if first <= o < len(data))


def warnings_of(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records
            if r.name == READER_LOG and r.levelno >= logging.WARNING]


@pytest.mark.parametrize("finish", [False, True], ids=["unfinished", "finished"])
def test_every_clean_cut_point_recovers_quietly(tmp_path: Path, finish: bool,
                                                caplog: pytest.LogCaptureFixture) -> None:
    sid = new_id()
    sizes = write_study(tmp_path, sid, 3, finish=finish)
    data = archive_path(tmp_path, sid).read_bytes()
    full, _ = read_raw(archive_path(tmp_path, sid))
    cut = tmp_path / "cut" / f"{sid}.mcap"
    cut.parent.mkdir()
    caplog.set_level(logging.DEBUG, logger=READER_LOG)
    # from the end of the study record on: inside record headers, lengths, compressed chunk
    # bodies, CRCs and (finished) the summary section
    offsets = cut_points(data, sizes[0])
    assert len(offsets) > 500
    for offset in offsets:
        cut.write_bytes(data[:offset])
        caplog.clear()
        messages, finished = read_raw(cut)
        assert not finished
        assert messages == full[: len(messages)], f"cut at {offset}: not a prefix"
        assert warnings_of(caplog) == [], f"cut at {offset} of {len(data)}"
    assert read_archive(cut).chunks.keys() == {"c0", "c1", "c2"}


def test_a_flipped_byte_is_still_reported_as_damage(tmp_path: Path,
                                                    caplog: pytest.LogCaptureFixture) -> None:
    """The other side: the quiet path above must not swallow real damage."""
    sid = new_id()
    write_study(tmp_path, sid, 3, finish=False)
    path = archive_path(tmp_path, sid)
    data = bytearray(path.read_bytes())
    ends = chunk_record_ends(bytes(data))
    data[(ends[2] + ends[3]) // 2] ^= 0xFF  # inside the MCAP chunk holding c1
    path.write_bytes(bytes(data))
    caplog.set_level(logging.WARNING, logger=READER_LOG)
    study = read_archive(path)
    assert sorted(study.chunks) == ["c0"]
    assert any("archive damaged" in m for m in warnings_of(caplog))
