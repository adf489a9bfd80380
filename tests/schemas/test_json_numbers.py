"""schemas.json_numbers.dumps: strict JSON, every non-finite number null, numpy values plain."""

from __future__ import annotations

import json

import numpy as np
import pytest

from schemas.json_numbers import dumps


@pytest.mark.parametrize("value, expected", [
    ({"a": [1.0, 2, "NaN"], "b": None}, {"a": [1.0, 2, "NaN"], "b": None}),  # the fast path
    ({"a": [1.0, float("nan")], "b": (float("inf"), -float("inf"))},
     {"a": [1.0, None], "b": [None, None]}),
    ({"x": np.float64(2.5), "y": np.array([1.0, np.nan]), "z": np.int64(3)},
     {"x": 2.5, "y": [1.0, None], "z": 3}),
], ids=["finite", "non-finite", "numpy"])
def test_dumps_is_strict_json_with_non_finite_numbers_as_null(value, expected) -> None:
    text = dumps(value, separators=(",", ":"))
    assert json.loads(text) == expected
    assert "NaN," not in text and "Infinity" not in text
