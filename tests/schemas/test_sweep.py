"""A sweep validated block by block (schemas.sweep) gives exactly the variants, hashes and errors of
validating every case on its own (schemas.study.expand_sweep_cases, the reference)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from schemas.base import DEFAULT_MAX_WORK
from schemas.parameters import BallastParams, PadParams, SleeperParams
from schemas.study import StudyRequest, expand_sweep_cases
from schemas.sweep import (
    FIELD_SEPARABLE,
    SweepVariants,
    blocks,
    content_hash_at,
    content_hashes,
    frequency_arrays,
)

GRID = {"start": 100, "stop": 2000, "count": 8, "spacing": "log"}

SWEEPS: dict[str, dict[str, Any]] = {
    "two separable fields": {"sweep": {"pad.stiffness": [1e8, 2e8, "3e8 N/m"],
                                       "pad.loss_factor": [0.1, 0.25]}},
    "every kind of block": {"absorber": {}, "sweep": {
        "absorber.length": [0.6, 1.2], "pad.stiffness": [1e8, 2e8],
        "rail.profile": ["60E1", "54E1"], "excitation.position": ["sleeper", "midspan"],
        "frequencies.count": [8, 16], "outputs.transfer_z": [[0.6], [1.2, 2.4]],
        "sleeper.mass": [100, 150.0], "ballast.loss_factor": [0.5, 1.0]}},
    "a whole group and one of its fields": {"sweep": {
        "pad": [{"stiffness": 1e8}, {"loss_factor": 0.2}], "pad.loss_factor": [0.3, 0.4],
        "track.sleepers_each_side": [20, "infinite"]}},
    "geometry paths together": {"absorber": {"length": 0.6}, "sweep": {
        "track.sleeper_spacing": [0.6, 0.65], "excitation.z": [0.0, 0.3],
        "absorber.centres": [[0.0], [0.3, -0.3]]}},
    "frequency values": {"sweep": {"frequencies": [{"values": [100, 200]},
                                                   {"start": 50, "stop": 500, "count": 5}],
                                   "pad.loss_factor": [0.2, 0.3]}},
}


def request_of(case: dict[str, Any]) -> StudyRequest:
    return StudyRequest.model_validate({"frequencies": GRID, **case})


def assert_same_variants(fast: Any, reference: list) -> None:
    assert len(fast) == len(reference)
    for a, b in zip(fast, reference, strict=True):
        assert a.model_dump_json() == b.model_dump_json()
        assert a == b
    assert content_hashes(fast) == [v.content_hash for v in reference]
    for got, want in zip(frequency_arrays(fast), reference, strict=True):
        np.testing.assert_array_equal(got, want.frequency_hz)


@pytest.mark.parametrize("case", SWEEPS.values(), ids=SWEEPS.keys())
def test_block_wise_expansion_equals_the_case_by_case_one(case: dict[str, Any]) -> None:
    request = request_of(case)
    variants = request.resolve()
    assert isinstance(variants, SweepVariants)
    reference = expand_sweep_cases(request, request.sweep, DEFAULT_MAX_WORK)
    assert_same_variants(variants, reference)
    assert variants == reference and request.work == sum(v.frequency_count for v in reference)
    assert variants[-1] == reference[-1] and variants[1:3] == reference[1:3]
    assert content_hash_at(variants, 1) == reference[1].content_hash
    with pytest.raises(IndexError):
        variants[len(reference)]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(stiffness=st.lists(st.floats(1e6, 1e10), min_size=1, max_size=3, unique=True),
       loss=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=3, unique=True),
       spacing=st.lists(st.sampled_from([0.3, 0.6, 1.0]), min_size=1, max_size=3, unique=True),
       z=st.lists(st.sampled_from([0.0, -0.9, 1.5, 2.5]), min_size=1, max_size=3, unique=True))
@example(stiffness=[1e8], loss=[0.1], spacing=[1.0, 0.3], z=[0.0, 1.5])  # off the track: the
# second spacing with the second z only, a combination no block's own cases contain
def test_any_valid_or_invalid_sweep_matches_the_reference(
        stiffness: list[float], loss: list[float], spacing: list[float], z: list[float]) -> None:
    """Random values, some out of bounds or off a short track (|z| <= 2 x spacing): the same
    variants, or the same error, as the case-by-case expansion."""
    doc = {"frequencies": GRID, "track": {"sleepers_each_side": 2}, "sweep": {
        "pad.stiffness": stiffness, "pad.loss_factor": loss,
        "track.sleeper_spacing": spacing, "excitation.z": z}}
    try:
        reference: list | None = list(StudyRequest.model_validate(
            doc, context={"case_by_case": True}).resolve())
        reference_error = None
    except ValidationError as exc:
        reference, reference_error = None, exc.errors(include_url=False)
    try:
        variants = StudyRequest.model_validate(doc).resolve()
    except ValidationError as exc:
        assert reference_error is not None, "refused a sweep the reference accepts"
        assert exc.errors(include_url=False) == reference_error
        return
    assert reference is not None, "accepted a sweep the reference refuses"
    assert_same_variants(variants, reference)


def test_blocks_put_separable_fields_alone_and_geometry_together() -> None:
    assert blocks(["pad.stiffness", "absorber.length", "pad.loss_factor", "excitation.z",
                   "rail.profile", "rail.area", "frequencies.count", "sleeper.mass"]) == [
        ("pad.stiffness",), ("absorber.length", "excitation.z"), ("pad.loss_factor",),
        ("rail.profile", "rail.area"), ("frequencies.count",), ("sleeper.mass",)]
    # a separable group set whole joins its fields' block
    assert blocks(["pad.stiffness", "pad", "ballast.stiffness"]) == [
        ("pad.stiffness", "pad"), ("ballast.stiffness",)]


@pytest.mark.parametrize("model", [PadParams, SleeperParams, BallastParams])
def test_field_separable_groups_have_no_validator_reading_two_fields(model: type) -> None:
    """The claim block-wise expansion rests on: a FIELD_SEPARABLE group's only model-level
    validator is the per-field unit parsing. A new one (reading several fields) must be judged
    against schemas.sweep before it joins this list."""
    decorators = model.__pydantic_decorators__
    assert {d.cls_var_name for d in decorators.model_validators.values()} == {"_with_units"}
    assert not decorators.field_validators and not decorators.root_validators
    assert model.__name__.removesuffix("Params").lower() in FIELD_SEPARABLE


def test_a_big_separable_sweep_validates_its_blocks_only_and_holds_little() -> None:
    """10^4 variants from 100 + 100 validated cases: each variant is built when indexed."""
    doc = {"frequencies": GRID, "sweep": {
        "pad.stiffness": [1e8 + 1e4 * i for i in range(100)],
        "pad.loss_factor": [0.1 + 1e-3 * i for i in range(100)]}}
    variants = StudyRequest.model_validate(doc).resolve()
    assert isinstance(variants, SweepVariants) and len(variants) == 10_000
    assert sum(len(c) for c in variants._cases) == 200
    v = variants[4321]
    assert v.overrides == {"pad.stiffness": 1e8 + 1e4 * 43, "pad.loss_factor": 0.1 + 1e-3 * 21}
    assert v.parameters.pad.stiffness == 1e8 + 1e4 * 43
    assert v.content_hash == variants.content_hashes[4321]
    assert len(set(variants.content_hashes)) == 10_000


def test_an_invalid_combination_is_reported_as_the_case_by_case_expansion_reports_it() -> None:
    """A force position off a short track for one spacing only: the geometry block's cases
    fail, and the error names the swept path and the case, as before."""
    doc = {"frequencies": GRID, "track": {"sleepers_each_side": 2}, "sweep": {
        "track.sleeper_spacing": [0.6, 0.3], "excitation.z": [0.0, 1.0],
        "pad.stiffness": [1e8, 2e8]}}
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(doc)
    errors = info.value.errors(include_url=False)
    assert {e["loc"][:2] for e in errors} == {("sweep", "excitation.z")}
    assert all("track.sleeper_spacing=0.3" in e["msg"] for e in errors)
