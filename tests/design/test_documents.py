"""The optimize and calibrate documents: the issue's forms are accepted, every bad input is a
ValidationError located at its field (the API's 422)."""

from __future__ import annotations

import copy
from typing import Any

import pytest
from pydantic import ValidationError

from schemas.design import QUANTITIES
from schemas.study import StudyRequest
from tests.design.conftest import case

OPTIMIZE = {  # the issue's document
    "parameters": {"absorber.k1": {"low": 2e6, "high": 5e7, "log": True},
                   "absorber.bottom.mass_per_length": {"low": 2, "high": 20},
                   "absorber.loss_factor": {"low": 0.05, "high": 0.5}},
    "objectives": [{"maximize": "decay_rate_en15461_band_mean", "bands_hz": [500, 2000]},
                   {"minimize": "absorber_mass_per_metre"}],
    "constraints": [{"decay_rate_iso3095_margin_db_per_m": {"min": 0}}],
    "trials": 200, "batch": 8, "seed": 1}
CALIBRATE = {  # the issue's document
    "parameters": {"pad.stiffness": {"low": 5e7, "high": 2e9, "log": True},
                   "pad.loss_factor": {"low": 0.05, "high": 0.5}},
    "measured": {"decay_rate_en15461": {"third_octave_hz": [250, 315, 400],
                                        "db_per_m": [8.1, 6.0, 3.9]}},
    "trials": 150, "seed": 1}
BASE = {**case(250, 2000), "absorber": {}}


def errors(doc: dict[str, Any]) -> list[tuple[tuple[Any, ...], str]]:
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(doc)
    return [(tuple(e["loc"]), e["msg"]) for e in info.value.errors()]


def edited(kind: str, path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    spec = copy.deepcopy(OPTIMIZE if kind == "optimize" else CALIBRATE)
    node = spec
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return {**BASE, kind: spec}


def test_the_issue_documents_are_accepted() -> None:
    opt = StudyRequest.model_validate({**BASE, "optimize": OPTIMIZE})
    assert opt.optimize is not None and opt.optimize.trials == 200
    assert [o.direction for o in opt.optimize.objectives] == ["maximize", "minimize"]
    cal = StudyRequest.model_validate({**BASE, "calibrate": CALIBRATE})
    assert cal.calibrate is not None
    assert cal.calibrate.measured.decay_rate_en15461.db_per_m == [8.1, 6.0, 3.9]


@pytest.mark.parametrize("others", [["sweep"], ["variants"], ["calibrate"],
                                    ["sweep", "calibrate"]])
def test_a_study_carries_at_most_one_of_sweep_variants_optimize_calibrate(
        others: list[str]) -> None:
    extra = {"sweep": {"pad.stiffness": [1e8, 2e8]}, "variants": [{"pad": {"stiffness": 1e8}}],
             "calibrate": CALIBRATE}
    found = errors({**BASE, "optimize": OPTIMIZE, **{k: extra[k] for k in others}})
    given = [k for k in ("sweep", "variants", "optimize", "calibrate")
             if k in others or k == "optimize"]
    assert [loc for loc, _ in found] == [(k,) for k in given[1:]]  # all but the first named
    assert all("at most one of sweep, variants, optimize, calibrate" in m for _, m in found)


@pytest.mark.parametrize("where", [("objectives", 0, "maximize"), ("objectives", 1, "minimize")])
def test_an_unknown_objective_lists_the_valid_quantities(where: tuple[Any, ...]) -> None:
    (loc, msg), = errors(edited("optimize", where, "decay_rate_max"))
    assert loc == ("optimize", *where)
    assert "'decay_rate_max'" in msg and all(name in msg for name in QUANTITIES)


def test_an_unknown_constraint_lists_the_valid_quantities() -> None:
    (loc, msg), = errors(edited("optimize", ("constraints", 0), {"mass": {"max": 3}}))
    assert loc == ("optimize", "constraints", 0)
    assert all(name in msg for name in QUANTITIES)


@pytest.mark.parametrize("kind, path", [("optimize", "absorber.k1"),
                                        ("calibrate", "pad.stiffness")])
@pytest.mark.parametrize("bounds, says", [
    ({"low": 5e7, "high": 5e7}, "must be below high"),
    ({"low": 6e7, "high": 5e7}, "must be below high"),
    ({"low": 0, "high": 5e7, "log": True}, "log bounds need low > 0"),
    ({"low": -1, "high": 5e7, "log": True}, "log bounds need low > 0")])
def test_bad_bounds_are_located_at_the_parameter(kind: str, path: str, bounds: dict[str, Any],
                                                 says: str) -> None:
    (loc, msg), = errors(edited(kind, ("parameters", path), bounds))
    assert loc == (kind, "parameters", path)
    assert says in msg


@pytest.mark.parametrize("kind", ["optimize", "calibrate"])
def test_an_unknown_dotted_path_names_the_fields_there_are(kind: str) -> None:
    (loc, msg), = errors(edited(kind, ("parameters", "absorber.k9"), {"low": 1, "high": 2}))
    assert loc == (kind, "parameters", "absorber.k9")
    assert "absorber has no field 'k9'" in msg and "k1" in msg


def test_a_path_outside_the_physics_groups_is_refused() -> None:
    (loc, msg), = errors(edited("optimize", ("parameters", "outputs.energy"),
                                {"low": 1, "high": 2}))
    assert loc == ("optimize", "parameters", "outputs.energy")
    assert "must start with one of" in msg


def test_a_bound_the_parameter_refuses_is_located_at_that_bound() -> None:
    (loc, msg), = errors(edited("optimize", ("parameters", "absorber.loss_factor"),
                                {"low": 0.05, "high": 50.0}))
    assert loc == ("optimize", "parameters", "absorber.loss_factor", "high")
    assert "absorber.loss_factor = 50.0" in msg


def test_absorber_parameters_need_an_absorber_in_the_study() -> None:
    found = errors({**BASE, "absorber": None, "optimize": OPTIMIZE})
    assert ("optimize", "parameters", "absorber.k1") in [loc for loc, _ in found]
    assert all("absorber is null" in m for _, m in found)


def test_measured_arrays_of_unequal_length() -> None:
    (loc, msg), = errors(edited("calibrate", ("measured", "decay_rate_en15461", "db_per_m"),
                                [8.1, 6.0]))
    assert loc == ("calibrate", "measured", "decay_rate_en15461")
    assert "third_octave_hz has 3 values and db_per_m 2" in msg


def test_an_unknown_measured_quantity_lists_the_valid_ones() -> None:
    spec = copy.deepcopy(CALIBRATE)
    spec["measured"]["decay_rate_5span"] = spec["measured"]["decay_rate_en15461"]
    (loc, msg), = errors({**BASE, "calibrate": spec})
    assert loc == ("calibrate", "measured")
    assert "'decay_rate_5span'" in msg and "decay_rate_en15461" in msg


def test_a_measured_band_outside_the_frequency_grid() -> None:
    (loc, msg), = errors(edited("calibrate", ("measured", "decay_rate_en15461",
                                              "third_octave_hz"), [250, 315, 2500]))
    assert loc == ("calibrate", "measured", "decay_rate_en15461", "third_octave_hz", 2)
    assert "2500 Hz band holds no frequency" in msg


def test_a_measured_band_that_is_not_a_nominal_centre() -> None:
    (loc, msg), = errors(edited("calibrate", ("measured", "decay_rate_en15461",
                                              "third_octave_hz"), [250, 300, 400]))
    assert loc[:4] == ("calibrate", "measured", "decay_rate_en15461", "third_octave_hz")
    assert "not a nominal one-third-octave centre" in msg


@pytest.mark.parametrize("bands, index", [([160, 1000], 0), ([500, 4000], 1)])
def test_objective_bands_outside_the_frequency_grid(bands: list[float], index: int) -> None:
    (loc, msg), = errors(edited("optimize", ("objectives", 0, "bands_hz"), bands))
    assert loc == ("optimize", "objectives", 0, "bands_hz", index)
    assert "holds no frequency of the study's grid" in msg


def test_constraint_bands_outside_the_frequency_grid() -> None:
    spec = copy.deepcopy(OPTIMIZE)
    spec["constraints"] = [{"decay_rate_en15461_band_min": {"min": 1, "bands_hz": [100, 400]}}]
    (loc, msg), = errors({**BASE, "optimize": spec})
    assert loc == ("optimize", "constraints", 0, "decay_rate_en15461_band_min", "bands_hz", 0)


def test_an_iso3095_margin_needs_an_iso3095_band_in_the_grid() -> None:
    spec = copy.deepcopy(OPTIMIZE)
    spec["constraints"] = []
    spec["objectives"] = [{"maximize": "decay_rate_iso3095_margin_db_per_m"}]
    (loc, msg), = errors({**case(100, 200, absorber={}), "optimize": spec})
    assert loc == ("optimize", "objectives", 0, "bands_hz")
    assert "no ISO 3095 band" in msg


def test_energy_reductions_need_absorber_parameters_only() -> None:
    spec = copy.deepcopy(OPTIMIZE)
    spec["objectives"] = [{"maximize": "rail_energy_reduction_db", "bands_hz": [500, 2000]}]
    spec["parameters"]["pad.stiffness"] = {"low": 1e8, "high": 1e9}
    (loc, msg), = errors({**BASE, "optimize": spec})
    assert loc == ("optimize", "objectives", 0)
    assert "every parameter must be an absorber.* path (not pad.stiffness)" in msg


def test_quantities_need_their_outputs() -> None:
    found = errors({**BASE, "outputs": {"decay_rate_en15461": False}, "calibrate": CALIBRATE})
    assert [loc for loc, _ in found] == [("outputs", "decay_rate_en15461")]


def test_the_work_cap_counts_every_trial() -> None:
    doc = {**BASE, "optimize": OPTIMIZE}
    n = len(BASE["frequencies"]["values"])
    StudyRequest.model_validate(doc, context={"max_work": 200 * n})
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(doc, context={"max_work": 200 * n - 1})
    assert [tuple(e["loc"]) for e in info.value.errors()] == [("optimize", "trials")]


def test_a_design_study_resolves_to_its_base_case() -> None:
    (variant,) = StudyRequest.model_validate({**BASE, "optimize": OPTIMIZE}).resolve()
    assert variant.overrides == {} and variant.parameters.absorber is not None
