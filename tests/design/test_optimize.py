"""Optimise against dense grids that find the optimum by brute force; replay gives the same
trials."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest

from schemas.design import OptimizeSpec
from schemas.study import StudyRequest
from services.design import trials
from services.design.local import local_evaluator
from services.design.optimize import OptimizeDriver, pareto_front
from services.design.quantities import OptimizeOutcome
from tests.design.conftest import case

GRID = 15  # per parameter: the grid evaluates GRID**2 designs
SLEEPERS = 30  # a short track: the optimiser and the grid see the same (cheap) model


def study(parameters: dict[str, Any], objectives: list[dict[str, Any]], trials_: int,
          constraints: list[dict[str, Any]] | None = None, seed: int = 1) -> StudyRequest:
    doc = case(500, 1250, absorber={})
    doc["track"] = {"sleepers_each_side": SLEEPERS}
    return StudyRequest.model_validate({**doc, "optimize": {
        "parameters": parameters, "objectives": objectives, "constraints": constraints or [],
        "trials": trials_, "batch": 8, "seed": seed}})


def grid(request: StudyRequest) -> list[tuple[dict[str, float], OptimizeOutcome]]:
    assert request.optimize is not None
    axes = []
    for path, b in request.optimize.parameters.items():
        axes.append([(path, b.from_unit(u)) for u in np.linspace(0, 1, GRID)])
    points = [dict(combo) for combo in itertools.product(*axes)]
    return list(zip(points, local_evaluator(request)(points), strict=True))


K1 = {"absorber.k1": {"low": 1.5e7, "high": 1.6e8, "log": True}}
ETA = {"absorber.loss_factor": {"low": 0.05, "high": 0.6}}
DECAY = {"maximize": "decay_rate_en15461_band_mean", "bands_hz": [500, 1250]}


def test_one_objective_comes_within_0p2_db_per_m_of_the_grid_best_in_a_fifth_of_the_work(
        ) -> None:
    request = study({**K1, **ETA}, [DECAY], trials_=GRID**2 // 5)
    best_grid = max(o.values[0] for _, o in grid(request))
    assert request.optimize is not None
    driver = trials.run(OptimizeDriver(request.optimize), local_evaluator(request))
    assert len(driver.records) <= GRID**2 // 5
    (best,) = driver.best()
    assert best.values[0] >= best_grid - 0.2, (best.values[0], best_grid)
    # The problem is not trivial: a typical design is well below the optimum. (It is smooth
    # enough that random search with this budget gets close too; so also check the sampler
    # learns: its last 16 trials sit far nearer the optimum than its first 16.)
    values = [r.values[0] for r in sorted(driver.records, key=lambda r: r.number)]
    assert float(np.median(values)) < best_grid - 0.3
    assert float(np.median(values[-16:])) > float(np.median(values[:16])) + 0.3


def epsilon_indicator(front: np.ndarray, reference: np.ndarray, scale: np.ndarray) -> float:
    """Smallest e (in units of `scale`) such that every reference point is weakly dominated by a
    front point shifted by e in every objective (all objectives maximised)."""
    gaps = (reference[:, None, :] - front[None, :, :]) / scale  # > 0: reference is better
    return float(np.max(np.min(np.max(gaps, axis=2), axis=1)))


def test_two_objectives_front_is_not_dominated_by_the_grid_front_beyond_tolerance() -> None:
    """Tolerance: 0.3 dB/m of decay rate and 1 kg/m of absorber mass (the grid's mass step is
    1.9 kg/m): no grid design beats a front design by more than that in both objectives."""
    mass = {"absorber.bottom.mass_per_length": {"low": 4.0, "high": 30.0}}
    request = study({**K1, **mass}, [DECAY, {"minimize": "absorber_mass_per_metre"}],
                    trials_=GRID**2 // 5)
    signs = np.array([1.0, -1.0])
    points = grid(request)
    grid_front = pareto_front([trials.TrialRecord(i, p, "complete", o.values)
                               for i, (p, o) in enumerate(points)], list(signs))
    assert request.optimize is not None
    driver = trials.run(OptimizeDriver(request.optimize), local_evaluator(request))
    front = driver.best()
    ours = np.array([r.values for r in front]) * signs
    theirs = np.array([r.values for r in grid_front]) * signs
    assert epsilon_indicator(theirs, ours, scale=np.array([0.3, 1.0])) <= 1.0
    # And it is a front, not one good design: it spans most of the grid front's decay rates.
    assert len(front) >= 5
    assert np.ptp(ours[:, 0]) >= 0.5 * np.ptp(theirs[:, 0])


def test_constraints_keep_infeasible_designs_out_of_the_best() -> None:
    limit = 12.0  # kg/m
    request = study({**K1, "absorber.bottom.mass_per_length": {"low": 4.0, "high": 30.0}},
                    [DECAY], trials_=40,
                    constraints=[{"absorber_mass_per_metre": {"max": limit}}])
    assert request.optimize is not None
    driver = trials.run(OptimizeDriver(request.optimize), local_evaluator(request))
    (best,) = driver.best()
    assert best.constraints[0] <= limit
    heavier = [r for r in driver.records if r.constraints[0] > limit]
    assert heavier, "the sampler never tried an infeasible design: the test proves nothing"
    # The constraint binds: heavier designs decay faster, and the best is not one of them.
    assert max(r.values[0] for r in heavier) > best.values[0]


def analytic(batch: list[dict[str, float]]) -> list[Any]:
    return [OptimizeOutcome((-(p["absorber.k1"] / 1e8 - 0.7) ** 2
                             - (p["absorber.loss_factor"] - 0.3) ** 2,), ()) for p in batch]


@pytest.mark.parametrize("objectives", [
    [DECAY], [DECAY, {"minimize": "absorber_mass_per_metre"}]], ids=["tpe", "nsga2"])
@pytest.mark.parametrize("cut", [0, 7, 8, 13, 29])
def test_rebuilt_from_its_trials_a_driver_asks_the_identical_next_trials(
        objectives: list[dict[str, Any]], cut: int) -> None:
    spec = OptimizeSpec.model_validate({"parameters": {**K1, **ETA}, "objectives": objectives,
                                        "trials": 40, "batch": 8, "seed": 7})
    n = len(objectives)

    def evaluate(batch: list[dict[str, float]]) -> list[Any]:
        return [OptimizeOutcome(o.values * n, ()) for o in analytic(batch)]

    full = trials.run(OptimizeDriver(spec), evaluate)
    records = sorted(full.records, key=lambda r: r.number)
    # Archive form: through JSON and back.
    archived = [trials.TrialRecord.from_json(r.to_json()) for r in records[:cut]]
    rebuilt = OptimizeDriver(spec, archived)
    nxt = rebuilt.ask()
    assert [t.number for t in nxt][:1] == [cut]
    assert [t.params for t in nxt] == [r.params for r in records[cut:cut + len(nxt)]]
    trials.run(rebuilt, evaluate)
    assert sorted((r.number, r.params, r.values) for r in rebuilt.records) == \
        [(r.number, r.params, r.values) for r in records]


def test_an_archive_from_another_seed_is_refused() -> None:
    spec = {"parameters": {**K1, **ETA}, "objectives": [DECAY], "trials": 16, "batch": 8}
    a = trials.run(OptimizeDriver(OptimizeSpec.model_validate({**spec, "seed": 1})), analytic)
    with pytest.raises(trials.ReplayMismatch):
        OptimizeDriver(OptimizeSpec.model_validate({**spec, "seed": 2}), a.records)
