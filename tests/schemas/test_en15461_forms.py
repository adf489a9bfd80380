"""The receptances at the EN 15461 points travel as |u|^2 (what workers send: half the bytes)
or complex (core.solver's form, earlier workers and archives): both give the same band decay
rates bitwise, a chunk carries exactly one of them, and a variant's chunks may mix them."""

from __future__ import annotations

import numpy as np
import pytest

from core import bands as core_bands
from core import metrics
from core.solver import solve
from schemas.bands import band_values
from schemas.chunk_check import (
    EN15461_COMPLEX,
    EN15461_SQUARED,
    compact,
    en15461_squared,
    result_problem,
)
from schemas.results import assemble
from schemas.study import StudyRequest


@pytest.fixture(scope="module")
def solved() -> tuple[object, np.ndarray, dict[str, np.ndarray]]:
    request = StudyRequest.model_validate({
        "absorber": {}, "track": {"sleepers_each_side": 20},
        "frequencies": {"third_octave": [250, 1000], "per_band": 12}})
    variant = request.resolve()[0]
    track, z, tz = variant.to_core()
    f = variant.frequency_hz
    return variant, f, solve(track, f, z_force=z, transfer_z=tz).arrays()


def test_band_decay_rates_from_the_squared_form_are_bitwise_those_from_the_complex(
        solved) -> None:
    variant, f, arrays = solved
    track, z, _ = variant.to_core()
    x = metrics.en15461_points(track, z)
    centres = np.asarray([250.0, 315.0, 400.0, 500.0, 630.0, 800.0, 1000.0])
    u = arrays[EN15461_COMPLEX]
    from_complex = core_bands.band_decay_rate_en15461(f, u, x, centres)
    from_squared = core_bands.band_decay_rate_en15461(
        f, core_bands.receptance_squared(u), x, centres, squared=True)
    assert from_squared.tobytes() == from_complex.tobytes()
    assert np.all(np.isfinite(from_complex))


def test_compact_halves_the_largest_array_and_a_chunk_fits_in_either_form(solved) -> None:
    variant, f, arrays = solved
    sent = compact(dict(arrays))
    assert EN15461_COMPLEX not in sent and sent[EN15461_SQUARED].dtype.str == "<f8"
    assert sent[EN15461_SQUARED].nbytes * 2 == arrays[EN15461_COMPLEX].nbytes
    np.testing.assert_array_equal(en15461_squared(sent), en15461_squared(arrays))
    assert result_problem(sent, variant, f) is None
    assert result_problem(dict(arrays), variant, f) is None


@pytest.mark.parametrize(("change", "reason"), [
    (lambda a: {k: v for k, v in a.items() if k != EN15461_SQUARED},
     f"arrays missing: {EN15461_SQUARED}"),
    (lambda a: {**a, EN15461_COMPLEX: a[EN15461_SQUARED].astype(complex)},
     f"unexpected arrays: {EN15461_COMPLEX}"),
    (lambda a: {**a, EN15461_SQUARED: a[EN15461_SQUARED].astype(np.float32)},
     "dtype <f4, expected <f8"),
    (lambda a: {**a, EN15461_SQUARED: a[EN15461_SQUARED][:, 1:]},
     f"array {EN15461_SQUARED} has shape"),
])
def test_a_chunk_with_neither_both_or_a_malformed_form_is_refused(solved, change,
                                                                   reason: str) -> None:
    variant, f, arrays = solved
    problem = result_problem(change(compact(dict(arrays))), variant, f)
    assert problem is not None and reason in problem, problem


def test_a_variant_whose_chunks_mix_the_forms_has_the_bands_of_either(solved) -> None:
    """A study resumed across versions: archived complex chunks, new squared ones."""
    variant, f, arrays = solved
    half = f.size // 2
    first = {k: (v[:half] if np.ndim(v) and len(v) == f.size else v) for k, v in arrays.items()}
    second = compact({k: (v[half:] if np.ndim(v) and len(v) == f.size else v)
                      for k, v in arrays.items()})
    mixed, known = assemble(variant, [first, second])
    whole, _ = assemble(variant, [compact(dict(arrays))])
    assert known.all() and set(mixed) == set(whole) and EN15461_COMPLEX not in mixed
    assert band_values(variant, mixed, known) == band_values(variant, whole, known)


def test_a_studys_variant_arrays_join_mixed_forms_as_one(solved) -> None:
    """services.coordinator.study.variant_arrays (plots, the distributed checks) on a resumed
    study: a complex first chunk, a squared second one, one |u|^2 array over the whole grid."""
    from services.coordinator.planning import ChunkPlan
    from services.coordinator.study import Study, variant_arrays

    variant, f, arrays = solved
    half = f.size // 2
    first = {k: (v[:half] if np.ndim(v) and len(v) == f.size else v) for k, v in arrays.items()}
    second = compact({k: (v[half:] if np.ndim(v) and len(v) == f.size else v)
                      for k, v in arrays.items()})
    vid = variant.content_hash
    study = Study(id="s", request=StudyRequest.model_validate(
        {"frequencies": {"values": [100.0]}}), variants=[variant],
        plan={"a": ChunkPlan("a", vid, (0,), 0, half),
              "b": ChunkPlan("b", vid, (0,), half, f.size)},
        results={"a": first, "b": second})
    joined = variant_arrays(study, 0)
    assert joined is not None and EN15461_COMPLEX not in joined
    assert joined[EN15461_SQUARED].tobytes() == compact(dict(arrays))[EN15461_SQUARED].tobytes()
