"""The archive's JSON encoding of arrays: exact for every value, strict JSON, validated shapes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from pydantic import ValidationError

from services.archive.records import ArrayRecord, decode_array, encode_array

DTYPES = [np.dtype("<f8"), np.dtype("<c16"), np.dtype("<i8"), np.dtype("|b1")]


def through_json(value: np.ndarray) -> np.ndarray:
    text = json.dumps(encode_array(value), allow_nan=False)  # strict JSON: no NaN tokens
    return decode_array(ArrayRecord.model_validate(json.loads(text)))


def assert_same_values(a: np.ndarray, b: np.ndarray) -> None:
    """Bitwise equal, except that every NaN only has to come back as a NaN."""
    assert a.dtype == b.dtype and a.shape == b.shape
    if a.dtype.kind in "fc":
        fa, fb = a.reshape(-1).view(np.float64), b.reshape(-1).view(np.float64)
        nan = np.isnan(fa)
        assert np.array_equal(nan, np.isnan(fb))
        assert fa[~nan].tobytes() == fb[~nan].tobytes()
    else:
        assert a.tobytes() == b.tobytes()


@settings(max_examples=150, deadline=None)
@given(hnp.arrays(dtype=st.sampled_from(DTYPES),
                  shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)))
def test_every_array_survives_json_exactly(value: np.ndarray) -> None:
    assert_same_values(through_json(value), value)


def test_non_finite_values_become_strings_and_negative_zero_keeps_its_sign() -> None:
    real = np.array([np.nan, np.inf, -np.inf, -0.0, 5e-324, 1.7976931348623157e308])
    assert encode_array(real)["re"][:4] == ["NaN", "Infinity", "-Infinity", -0.0]
    out = through_json(real)
    assert_same_values(out, real)
    assert np.signbit(out[3])
    cplx = np.array([complex(np.nan, -np.inf), complex(-0.0, 0.0), 1e-300 + 1e300j])
    record = encode_array(cplx)
    assert (record["re"][0], record["im"][0]) == ("NaN", "-Infinity")
    out = through_json(cplx)
    assert_same_values(out, cplx)
    assert np.signbit(out.real[1]) and not np.signbit(out.imag[1])


def test_other_integer_and_float_widths_are_widened() -> None:
    assert through_json(np.arange(4, dtype=np.int16)).dtype == np.dtype("<i8")
    assert through_json(np.ones(3, dtype=np.float32)).dtype == np.dtype("<f8")
    with pytest.raises(TypeError, match="cannot encode"):
        encode_array(np.array(["text"]))


@pytest.mark.parametrize("record", [
    {"dtype": "<f8", "shape": [3], "re": [1.0, 2.0]},
    {"dtype": "<c16", "shape": [1], "re": [1.0]},
    {"dtype": "<f8", "shape": [1], "re": [1.0], "im": [0.0]},
    {"dtype": "<c16", "shape": [2], "re": [1.0, 2.0], "im": [0.0]},
    {"dtype": "<f4", "shape": [1], "re": [1.0]},
    {"dtype": "<f8", "shape": [1], "re": ["nan"]},
    {"dtype": "<f8", "shape": [1], "re": ["1.5"]},
], ids=["short", "complex-without-im", "real-with-im", "short-im", "dtype", "nan-spelling",
        "number-as-text"])
def test_inconsistent_records_are_refused(record: dict) -> None:
    with pytest.raises(ValidationError):
        ArrayRecord.model_validate(record)
