"""A finished study's results streamed a batch of variants at a time, its arrays read back by
seeking (services.coordinator.results_view, services.archive.seek, services.results.stream), are
the document, CSV and Parquet that building everything at once from the archive gives."""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pytest

from schemas.chunk_check import EN15461_SQUARED
from schemas.json_numbers import dumps
from schemas.study import StudyRequest
from services.api.parquet import results_parquet
from services.archive.reader import ArchiveError, iter_chunks_in_time_order, read_archive
from services.archive.records import ArrayRecord, decode_array
from services.archive.results import document_from_chunks
from services.archive.seek import ChunkSeeker
from services.coordinator import results_view
from services.results.stream import csv_chunks, json_chunks, table_header, write_parquet
from services.results.tables import results_csv

SWEEP = {"name": "streamed", "track": {"sleepers_each_side": 30},
         "frequencies": {"start": 50, "stop": 3000, "count": 160, "spacing": "log"},
         "outputs": {"transfer_z": [0.6]},
         "sweep": {"pad.stiffness": [1e8, 2e8, 4e8], "absorber": [None, {"length": 1.2}]}}


def canonical(doc: object) -> object:
    return json.loads(dumps(doc, separators=(",", ":")))  # NaN as null, as served


@pytest.fixture
def finished(bus_settings, start_coordinator, thread_workers, monkeypatch):
    """A finished six-variant study (a 160-frequency chunk each) and its reference document,
    built whole from every archived chunk; batches of 200 frequencies (one variant each) force
    a seek per variant."""
    monkeypatch.setattr(results_view, "BATCH_POINTS", 200)
    settings = bus_settings()
    coord = start_coordinator(settings)
    request = StudyRequest.model_validate(SWEEP)
    status = coord.submit(request)
    thread_workers(settings)
    assert coord.wait(status.id, timeout=120).status == "done"
    archived = read_archive(coord.archive_path(status.id))
    reference = document_from_chunks(request, request.resolve(),
                                     iter_chunks_in_time_order(archived), study_id=status.id,
                                     status="done")
    return coord, status.id, reference


def test_the_streamed_document_is_the_document_built_whole(finished) -> None:
    coord, study_id, reference = finished
    streamed = coord.results_stream(study_id)
    assert streamed.built is None  # read back a batch at a time, not built whole
    assert canonical(streamed.document()) == canonical(reference)
    assert canonical(coord.results(study_id)) == canonical(reference)
    served = json.loads(b"".join(json_chunks(streamed.version, streamed.study, streamed.docs(),
                                             streamed.whole)))
    assert list(served) == ["version", "variants", "study"]  # study last: complete known then
    assert served == canonical(reference)


def test_the_streamed_tables_are_the_tables_of_the_whole_document(finished) -> None:
    coord, study_id, reference = finished
    streamed = coord.results_stream(study_id)
    header = table_header(streamed.skeletons())
    text = b"".join(csv_chunks(header, streamed.docs())).decode()
    assert text == results_csv(reference)
    out = io.BytesIO()
    write_parquet(header, streamed.docs(), out, study_id)
    got = pd.read_parquet(io.BytesIO(out.getvalue()))
    want = pd.read_parquet(io.BytesIO(results_parquet(reference)))
    pd.testing.assert_frame_equal(got, want)
    assert len(got) == 6 * 160 and got["decay_rate_unreliable"].dtype == bool


def test_computed_only_leaves_out_what_was_never_computed(finished) -> None:
    coord, study_id, reference = finished
    streamed = coord.results_stream(study_id, computed_only=True)
    assert streamed.whole and len(list(streamed.docs())) == 6  # all computed: nothing left out


def test_seeking_gives_the_archived_arrays_bitwise_and_names_a_missing_record(finished) -> None:
    coord, study_id, _ = finished
    path = coord.archive_path(study_id)
    archived = read_archive(path)
    chosen = sorted(archived.chunks)[::4]
    with ChunkSeeker(path) as seeker:
        got = {c.chunk_id: c for c in seeker.chunks(
            {cid: archived.chunks[cid].log_time_ns for cid in chosen})}
        assert sorted(got) == chosen
        for cid in chosen:
            for name, arr in archived.chunks[cid].arrays.items():
                assert got[cid].arrays[name].tobytes() == arr.tobytes(), name
            np.testing.assert_array_equal(got[cid].frequency_hz, archived.chunks[cid].frequency_hz)
        with pytest.raises(ArchiveError, match="missing where the index places them"):
            list(seeker.chunks({"0" * 24: archived.chunks[chosen[0]].log_time_ns}))


def test_streamed_json_is_strict_with_non_finite_numbers_as_null() -> None:
    docs = [{"complete": True, "x": [1.0, float("nan")]}, {"complete": False, "x": [float("inf")]}]
    text = b"".join(json_chunks(1, {"id": "s"}, iter(docs))).decode()
    assert json.loads(text) == {"version": 1, "variants": [
        {"complete": True, "x": [1.0, None]}, {"complete": False, "x": [None]}],
        "study": {"id": "s", "complete": False}}
    assert "NaN" not in text and "Infinity" not in text


def test_a_finished_variant_and_its_events_read_only_their_chunks(finished, monkeypatch) -> None:
    """Plots (variant arrays) and replayed chunk events of a finished study seek their chunks:
    the same arrays as the whole archive gives, without reading it whole."""
    coord, study_id, reference = finished
    archived = read_archive(coord.archive_path(study_id))
    monkeypatch.setattr(type(coord._archives), "finished", lambda *a: pytest.fail("read whole"))
    got = coord.variant_arrays(study_id, 4)
    assert got is not None
    want = reference["variants"][4]["point_receptance"]
    np.testing.assert_array_equal(got["point_receptance"].real, want["re"])
    np.testing.assert_array_equal(got["point_receptance"].imag, want["im"])
    chunk_events = [e for e in coord.events(study_id, 0, timeout=0) if e.kind == "chunk"]
    assert len(chunk_events) == len(archived.chunks) == 6
    for event in chunk_events:
        arrays = archived.chunks[event.data["chunk_id"]].arrays
        for name in ("frequency_hz", "point_receptance", EN15461_SQUARED):
            got_array = decode_array(ArrayRecord.model_validate(event.data["arrays"][name]))
            assert got_array.tobytes() == arrays[name].tobytes(), name
