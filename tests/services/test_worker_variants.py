"""A worker validates each variant document once, not once per chunk (and never trusts a hash)."""

from __future__ import annotations

import numpy as np
import pydantic
import pytest

from schemas.messages import ChunkTask
from schemas.study import StudyRequest
from services import worker
from services.worker import VARIANT_CACHE, task_variant


def _docs(n: int) -> list[dict]:
    request = StudyRequest.model_validate({
        "frequencies": {"start": 100, "stop": 1000, "count": 50},
        "sweep": {"pad.stiffness": [1e8 + 1e6 * i for i in range(n)]}})
    return [v.model_dump(mode="json") for v in request.resolve()]


def _task(doc: dict, chunk: int = 0) -> ChunkTask:
    return ChunkTask(study_id="s" * 32, chunk_id=f"{chunk:024d}", attempt=1, lease_seconds=60,
                     variant=doc, frequency_hz=np.array([100.0, 200.0]), lease_token="t")


@pytest.fixture(autouse=True)
def _empty_cache() -> None:
    worker._variants.clear()


def test_chunks_of_one_variant_share_one_validated_variant() -> None:
    (doc,) = _docs(1)
    first = task_variant(_task(doc, 0))
    assert task_variant(_task(dict(doc), 1)) is first  # an equal document: the same object
    assert first.content_hash == doc["content_hash"]


def test_a_document_claiming_a_cached_hash_is_validated_again_and_refused() -> None:
    (doc,) = _docs(1)
    task_variant(_task(doc))
    forged = {**doc, "parameters": {**doc["parameters"],
                                    "pad": {**doc["parameters"]["pad"], "stiffness": 3e8}}}
    with pytest.raises(pydantic.ValidationError, match="content_hash"):
        task_variant(_task(forged))


def test_the_cache_keeps_the_most_recent_variants_only() -> None:
    docs = _docs(VARIANT_CACHE + 1)
    first = task_variant(_task(docs[0]))
    for doc in docs[1:]:
        task_variant(_task(doc))
    assert len(worker._variants) == VARIANT_CACHE
    assert task_variant(_task(docs[0])) is not first  # evicted, validated anew
    assert task_variant(_task(docs[0])).content_hash == first.content_hash
