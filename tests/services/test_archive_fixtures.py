"""Archives written by earlier archive formats still read, replay and resume.

tests/data/archive_v1/ was written by the code of commit c4250cb (format 1: JSON chunk records):
``8ebab7cb....mcap`` is a finished two-chunk bare-track study made by ``railsweep run``,
``bebab7cb....mcap`` the same study cut after its first chunk (what a crash leaves: flushed, never
finished), and ``results.json`` the results document that code built from the finished archive.

tests/data/archive_v2/ was written the same way by the code of commit 4ec6f49 (format 2: protobuf
chunk records, every variant document on /study): a two-variant sweep of the pad stiffness
(``5e5697c9....mcap`` finished, ``6e5697c9....mcap`` cut after its first chunk, written with
that code's ArchiveWriter from the finished one's records) and its ``results.json``.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from services.archive.reader import read_archive
from services.archive.records import SCHEMA_VERSION
from services.archive.replay import describe, schedule
from services.archive.results import results_document
from services.settings import Settings
from tests.support.workers import worker_threads

DATA = Path(__file__).resolve().parents[1] / "data"


@dataclass(frozen=True)
class Fixture:
    version: int
    done: Path
    cut: Path
    with_bands: bool  # results.json has the variants' EN 15461 `bands` (added after format 1)

    def expected_document(self) -> dict:
        return json.loads((self.done.parent / "results.json").read_text())

    def comparable(self, doc: dict) -> dict:
        return doc if self.with_bands else without_bands(doc)


V1 = Fixture(1, DATA / "archive_v1" / "8ebab7cbade04405989ee3e29eea9e45.mcap",
             DATA / "archive_v1" / "bebab7cbade04405989ee3e29eea9e45.mcap", with_bands=False)
V2 = Fixture(2, DATA / "archive_v2" / "5e5697c9024d47c2952add2f98ee5f41.mcap",
             DATA / "archive_v2" / "6e5697c9024d47c2952add2f98ee5f41.mcap", with_bands=True)
FIXTURES = pytest.mark.parametrize("fx", [V1, V2], ids=["v1", "v2"])
CHUNK_KIND = {1: "JSON", 2: "protobuf"}


def without_bands(doc: dict) -> dict:
    """`doc` without its variants' `bands` (EN 15461 band values, schemas.results): added to the
    results document after the v1 results.json was written, they are computed from the archived
    arrays when a document is built, so a v1 archive gets them too, but that fixture has none."""
    assert all(v.get("bands") is not None for v in doc["variants"])
    return _no_bands(doc)


def _no_bands(doc: dict) -> dict:
    return {**doc, "variants": [{k: x for k, x in v.items() if k != "bands"}
                                for v in doc["variants"]]}


def canonical(doc: dict) -> str:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)


def numbers(value: object) -> list[float]:
    """Every number of a JSON document, in a fixed order (for a tolerance comparison)."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return []
    if isinstance(value, int | float):
        return [float(value)]
    if isinstance(value, list):
        return [x for v in value for x in numbers(v)]
    assert isinstance(value, dict)
    return [x for k in sorted(value) for x in numbers(value[k])]


@FIXTURES
def test_an_old_archive_reads_as_its_version_with_its_results_document_unchanged(
        fx: Fixture) -> None:
    study = read_archive(fx.done)
    assert study.complete and study.summary is not None and study.summary.status == "done"
    assert len(study.chunks) == 2
    assert study.format_version == fx.version
    assert (f"format: railsweep archive {fx.version} ({CHUNK_KIND[fx.version]} chunk records)"
            in describe(study))
    # the floats were stored as shortest round-trip decimals (v1) or their bytes (v2): decoding
    # is exact, so what the document takes from the archived arrays is what it was when the
    # archive was written, character for character
    doc, want = fx.comparable(results_document(study)), fx.expected_document()
    assert canonical(_no_bands(doc)) == canonical(_no_bands(want))
    if fx.with_bands:
        # the band values are computed when a document is built (band means: a matrix product,
        # whose last bits depend on the CPU's BLAS kernels); 1e-9 relative is far above that
        # (~1e-12) and far below any change of the band procedure
        got_bands = [v["bands"] for v in doc["variants"]]
        want_bands = [v["bands"] for v in want["variants"]]
        assert [sorted(b) for b in got_bands] == [sorted(b) for b in want_bands]
        np.testing.assert_allclose(numbers(got_bands), numbers(want_bands), rtol=1e-9, atol=0.0)


@FIXTURES
def test_an_old_archive_replays_every_chunk_as_a_bus_frame(fx: Fixture) -> None:
    study = read_archive(fx.done)
    items = schedule(study, speed=None)
    assert [s.chunk.chunk_id for s in items] == sorted(
        study.chunks, key=lambda c: study.chunks[c].log_time_ns)
    for item in items:
        frame = item.chunk.to_result(study.study_id).to_bytes()
        assert len(frame) > 0
        np.testing.assert_array_equal(item.chunk.arrays["frequency_hz"], item.chunk.frequency_hz)


@FIXTURES
def test_a_cut_old_archive_resumes_its_missing_chunk_and_finishes(
        fx: Fixture, tmp_path: Path, bus_settings, start_coordinator) -> None:
    settings: Settings = bus_settings(archive=tmp_path / "archive")
    settings.archive.mkdir()
    shutil.copy(fx.cut, settings.archive / fx.cut.name)
    cut = read_archive(fx.cut)
    assert not cut.complete and len(cut.chunks) == 1
    coord = start_coordinator(settings)
    study_id = cut.study_id
    assert coord.get(study_id).chunks_done == 1
    with worker_threads(settings, 1):
        final = coord.wait(study_id, timeout=120)
    assert (final.status, final.chunks_done, final.chunks_total) == ("done", 2, 2)
    resumed = read_archive(settings.archive / fx.cut.name)
    # the resume rewrote it in today's format: binary chunk records, the same arrays, the
    # /study record as it was (its variant documents read as before)
    assert resumed.complete and resumed.format_version == SCHEMA_VERSION
    assert (f"format: railsweep archive {SCHEMA_VERSION} (protobuf chunk records)"
            in describe(resumed))
    assert resumed.study == cut.study
    kept = next(iter(cut.chunks.values()))
    for name, arr in kept.arrays.items():  # the archived chunk is kept, not recomputed
        assert resumed.chunks[kept.chunk_id].arrays[name].tobytes() == arr.tobytes(), name
    doc = fx.comparable(results_document(resumed))
    want = fx.expected_document()
    assert doc["study"]["id"] == study_id
    doc["study"]["id"] = want["study"]["id"]
    # the second chunk was solved again here: same formulas, but the compiled kernels may round
    # differently in the last bits on another CPU; relative 1e-9 is far above that rounding
    # (about 1e-15 times the condition of a well-conditioned 4x4 solve) yet catches any decoding
    # or ordering error (those change values at the first digits)
    got, exp = numbers(doc), numbers(want)
    assert len(got) == len(exp)
    np.testing.assert_allclose(got, exp, rtol=1e-9, atol=0.0)


@pytest.mark.parametrize("path", [V1.done, V1.cut, V2.done, V2.cut],
                         ids=["v1-finished", "v1-cut", "v2-finished", "v2-cut"])
def test_the_fixtures_stay_small(path: Path) -> None:
    assert path.stat().st_size < 64 * 1024
