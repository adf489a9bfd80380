"""Format 3: a sweep's archive records its variants by content hash; reading expands the request
again and checks those hashes, so an archive is never read with other physics than it holds."""

from __future__ import annotations

import json
import uuid
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from schemas.messages import StudySummary
from schemas.study import StudyRequest
from schemas.sweep import SweepVariants
from services.archive.reader import ArchiveError, read_archive
from services.archive.records import SCHEMA_VERSION, StudyRecordSchema
from services.archive.replay import describe
from services.archive.results import archived_variants
from services.archive.writer import ArchiveWriter

DOC = {"frequencies": {"start": 100, "stop": 2000, "count": 8, "spacing": "log"},
       "sweep": {"pad.stiffness": [1e8, 2e8, 4e8], "ballast.loss_factor": [0.5, 1.0]}}


def archived(tmp_path: Path, request: StudyRequest, variants) -> Path:
    """A finished (cancelled, chunkless) archive of the study."""
    study_id = uuid.uuid4().hex
    with ArchiveWriter.create(tmp_path, study_id, request, variants, ["c0"]) as writer:
        writer.finish(StudySummary(study_id=study_id, status="cancelled", chunks_done=0,
                                   chunks_total=1))
    return tmp_path / f"{study_id}.mcap"


def test_a_sweep_archive_holds_hashes_and_reads_back_the_same_variants(tmp_path: Path) -> None:
    request = StudyRequest.model_validate(DOC)
    variants = request.resolve()
    assert isinstance(variants, SweepVariants)
    study = read_archive(archived(tmp_path, request, variants))
    assert study.format_version == SCHEMA_VERSION == 3
    assert study.variants == [] and study.variant_count == 6
    assert study.study.variant_hashes == [v.content_hash for v in variants]
    again = archived_variants(study, StudyRequest.model_validate(study.request))
    assert list(again) == list(variants)
    assert "variants: 6 (a sweep's, by content hash)" in describe(study)


def test_a_list_of_variants_is_still_written_out_whole(tmp_path: Path) -> None:
    request = StudyRequest.model_validate({**DOC, "sweep": None, "variants": [
        {"pad": {"stiffness": 1e8}}, {"pad": {"stiffness": 2e8}}]})
    study = read_archive(archived(tmp_path, request, request.resolve()))
    assert study.study.variant_hashes is None and len(study.variants) == 2
    assert archived_variants(study, request) == request.resolve()


def test_the_study_record_still_validates_against_its_channel_schema(tmp_path: Path) -> None:
    """What Foxglove and the mcap library see: the /study message against the JSON schema the
    channel carries."""
    request = StudyRequest.model_validate(DOC)
    path = archived(tmp_path, request, request.resolve())
    with open(path, "rb") as f:
        for schema, _, message in make_reader(f).iter_messages(topics=["/study"]):
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
    assert "variant_hashes" in StudyRecordSchema.model_json_schema()["properties"]


def test_hashes_that_the_request_no_longer_resolves_to_are_refused(tmp_path: Path) -> None:
    request = StudyRequest.model_validate(DOC)
    variants = request.resolve()
    study = read_archive(archived(tmp_path, request, variants))
    assert study.study.variant_hashes is not None
    study.study.variant_hashes[2] = "0" * 64  # what another resolution of the physics gives
    with pytest.raises(ArchiveError, match="resolves to variants other than the 6 it recorded"):
        archived_variants(study, request)
