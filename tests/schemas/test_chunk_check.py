"""A chunk result fits its task only with every array, dtype, shape, frequency and position."""

from __future__ import annotations

import numpy as np
import pytest

from core.solver import solve
from schemas.chunk_check import non_finite, result_problem
from schemas.study import StudyRequest


@pytest.fixture(scope="module")
def solved() -> tuple[object, np.ndarray, dict[str, np.ndarray]]:
    request = StudyRequest.model_validate({
        "absorber": {}, "excitation": {"z": 0.3}, "track": {"sleepers_each_side": 10},
        "frequencies": {"start": 100, "stop": 2000, "count": 8},
        "outputs": {"transfer_z": [0.6, 1.2], "forces": True}})
    variant = request.resolve()[0]
    track, z, tz = variant.to_core()
    f = variant.frequency_hz
    return variant, f, solve(track, f, z_force=z, transfer_z=tz, forces=True).arrays()


def test_the_solvers_own_output_fits(solved) -> None:
    variant, f, arrays = solved
    assert result_problem(arrays, variant, f) is None


@pytest.mark.parametrize(("change", "reason"), [
    (lambda a: {k: v for k, v in a.items() if k != "energy_rail"}, "arrays missing: energy_rail"),
    (lambda a: {"frequency_hz": a["frequency_hz"]}, "arrays missing"),
    (lambda a: {**a, "extra": a["energy_rail"]}, "unexpected arrays: extra"),
    (lambda a: {**a, "transfer_receptance": a["transfer_receptance"][:, 0]},
     "array transfer_receptance has shape"),
    (lambda a: {**a, "energy_rail": a["energy_rail"][:-1]}, "array energy_rail has shape"),
    (lambda a: {**a, "point_receptance": a["point_receptance"].real}, "dtype <f8, expected <c16"),
    (lambda a: {**a, "frequency_hz": a["frequency_hz"] * (1 + 1e-15)}, "frequency_hz differ"),
    (lambda a: {**a, "z_force": np.asarray([0.9])}, "load position"),
    (lambda a: {**a, "transfer_z": a["transfer_z"][::-1].copy()}, "transfer_z positions"),
    (lambda a: {**a, "energy_upper": np.full_like(a["energy_upper"], np.inf)},
     "energy_upper holds 8 non-finite"),
    (lambda a: {**a, "pad_forces": a["pad_forces"][:, :, None]}, "array pad_forces has shape"),
])
def test_each_defect_is_refused_with_its_reason(solved, change, reason: str) -> None:
    variant, f, arrays = solved
    problem = result_problem(change(dict(arrays)), variant, f)
    assert problem is not None and reason in problem, problem


def test_non_finite_names_the_array_and_ignores_integer_and_boolean_ones() -> None:
    assert non_finite({"a": np.ones(3), "b": np.ones(2, dtype=bool)}) is None
    assert "array c holds 1 non-finite" in str(non_finite({"c": np.array([1.0, np.nan])}))
