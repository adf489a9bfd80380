"""The design loop on its own: bare track first, trials as variants, restart from records,
invalid designs failing without compute; its results document and plots."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from schemas.study import StudyRequest
from services.design.local import solve_variant
from services.design.loop import DesignLoop
from services.design.plots import DESIGN_PLOTS, PlotUnavailable, design_plot
from services.design.results import design_results_document
from tests.design.conftest import case

OPTIMIZE = {"parameters": {"absorber.k1": {"low": 1.5e7, "high": 1.6e8, "log": True},
                           "absorber.bottom.mass_per_length": {"low": 4.0, "high": 30.0}},
            "objectives": [{"maximize": "rail_energy_reduction_db", "bands_hz": [500, 1250]},
                           {"minimize": "absorber_mass_per_metre"}],
            "trials": 20, "batch": 8, "seed": 3}
PNG = b"\x89PNG\r\n\x1a\n"


def run(loop: DesignLoop, solved: dict[int, Any] | None = None) -> list[int]:
    """Compute every pending variant in process until done; indices in computing order."""
    order = []
    while not loop.done:
        pending = loop.pending()
        assert pending or loop.done
        for v in pending:
            arrays = solve_variant(v)
            order.append(v.index)
            if solved is not None:
                solved[v.index] = arrays
            loop.solved(v, arrays)
    return order


def request(**spec: Any) -> StudyRequest:
    return StudyRequest.model_validate({**case(500, 1250, absorber={}),
                                        "optimize": {**OPTIMIZE, **spec}})


def test_the_bare_track_is_computed_once_first_then_one_variant_per_trial() -> None:
    loop = DesignLoop(request())
    order = run(loop)
    assert order[0] == 0 and order.count(0) == 1
    assert len(loop.records) == 20
    numbers = [r.number for r in loop.records]
    assert numbers == list(range(20))
    # each computed trial variant carries its trial's parameters
    for r in loop.records:
        assert loop.variant(r.number).overrides == r.params
        assert loop.variant(r.number).index == r.number + 1


def test_a_restarted_loop_computes_only_what_the_records_lack() -> None:
    full = DesignLoop(request())
    run(full)
    records = full.records
    for cut in (3, 8, 13):
        loop = DesignLoop(request(), records[:cut])
        order = run(loop)
        assert order[0] == 0  # the bare track's arrays are handed in again (from the archive)
        assert sorted(order[1:]) == [n + 1 for n in range(cut, 20)]
        assert [r.to_json() for r in loop.records] == [r.to_json() for r in records]


def test_a_design_the_schema_refuses_fails_without_being_computed() -> None:
    # Each bound alone is valid (the schema probes them), but a force at z > 30 m lies beyond a
    # 60-sleeper track with 0.5 m spacing: some combinations are invalid variants.
    doc = {**case(500, 1250), "optimize": {
        "parameters": {"track.sleeper_spacing": {"low": 0.5, "high": 0.7},
                       "excitation.z": {"low": 0.0, "high": 35.5}},
        "objectives": [{"maximize": "decay_rate_en15461_band_mean"}], "trials": 24, "batch": 8,
        "seed": 2}}
    loop = DesignLoop(StudyRequest.model_validate(doc))
    computed: list[dict[str, Any]] = []
    while not loop.done:
        for v in loop.pending():
            computed.append(v.overrides)
            loop.solved(v, solve_variant(v))
    invalid = [r for r in loop.records if r.state == "failed"]
    assert invalid, "no invalid combination was sampled: the test proves nothing"
    for r in invalid:
        assert r.error is not None and r.error.startswith("invalid design")
        assert r.params["excitation.z"] > 60 * r.params["track.sleeper_spacing"]
        assert r.params not in computed
    assert len(computed) == 24 - len(invalid)


def test_results_document_carries_bare_and_front_variants_and_every_trial() -> None:
    loop = DesignLoop(request())
    arrays: dict[int, Any] = {}
    run(loop, arrays)
    doc = design_results_document(loop, arrays, study_id="x", status="done")
    json.dumps(doc, allow_nan=False)
    block = doc["optimization"]
    assert [v["index"] for v in doc["variants"]] == [0] + block["best_variant_indices"]
    assert doc["variants"][0]["parameters"]["absorber"] is None
    assert len(block["trial_records"]) == 20 and doc["study"]["complete"]
    front = [r for r in block["trial_records"] if r["number"] in block["best_numbers"]]
    assert len(front) >= 2
    masses = [r["values"][1] for r in front]
    reductions = [r["values"][0] for r in front]
    # along a front, more mass buys more reduction
    assert np.all(np.diff(np.array(reductions)[np.argsort(masses)]) > 0)


def test_every_design_plot_draws_or_says_why_not() -> None:
    loop = DesignLoop(request())
    arrays: dict[int, Any] = {}
    run(loop, arrays)
    doc = design_results_document(loop, arrays)
    for name in ("history", "pareto", "params", "best_bands"):
        assert design_plot(doc, name).startswith(PNG), name
    with pytest.raises(PlotUnavailable, match="calibrate"):
        design_plot(doc, "calibration")
    with pytest.raises(KeyError):
        design_plot(doc, "nope")
    assert set(DESIGN_PLOTS) >= {"history", "pareto", "params", "best_bands", "calibration"}
