"""The optimise driver: Optuna (TPE or CMA-ES for one objective, NSGA-II for several), seeded,
with constraints through Trial.set_constraint (Optuna 5); the best trial or the Pareto front of
the feasible ones."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import optuna

from schemas.design import OptimizeSpec
from services.design.optuna_batches import OptunaBatches
from services.design.quantities import OptimizeOutcome
from services.design.trials import ReplayMismatch, Trial, TrialRecord


def make_sampler(spec: OptimizeSpec) -> optuna.samplers.BaseSampler:
    """The sampler the document asks for ("auto": TPE for one objective, NSGA-II for several)."""
    kind = spec.sampler
    if kind == "auto":
        kind = "tpe" if len(spec.objectives) == 1 else "nsga2"
    if kind == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=spec.seed, warn_independent_sampling=False)
    if kind == "nsga2":
        # Several generations within the budget, each at least one batch.
        population = max(spec.batch, min(50, spec.trials // 5), 4)
        return optuna.samplers.NSGAIISampler(seed=spec.seed, population_size=population)
    # Constraints reach the samplers through Trial.set_constraint (services.design.optuna_batches)
    return optuna.samplers.TPESampler(seed=spec.seed, multivariate=True, constant_liar=True)


def violations(spec: OptimizeSpec, constraints: Sequence[float]) -> list[float]:
    """Each constraint's violation (<= 0 feasible) for the constraint quantities."""
    return [limits.violation(v) for (_, limits), v in
            zip(spec.constraint_items(), constraints, strict=True)]


def dominates(a: Sequence[float], b: Sequence[float], signs: Sequence[float]) -> bool:
    """True if `a` is no worse than `b` in every objective and better in one (signs: +1
    maximise, -1 minimise)."""
    better = False
    for x, y, s in zip(a, b, signs, strict=True):
        if s * x < s * y:
            return False
        better = better or s * x > s * y
    return better


def pareto_front(records: Sequence[TrialRecord], signs: Sequence[float]) -> list[TrialRecord]:
    """The non-dominated records (by their values), in trial order."""
    return [r for r in records
            if not any(dominates(o.values, r.values, signs) for o in records if o is not r)]


class OptimizeDriver:
    """Ask-and-tell optimisation of one study's `optimize` document.

    Build it with the archived records to resume: they are replayed (asked again and checked,
    then told) and the next `ask` gives exactly the trials an uninterrupted run would have.
    """

    def __init__(self, spec: OptimizeSpec, records: Sequence[TrialRecord] = ()) -> None:
        self.spec = spec
        self.signs = [1.0 if o.direction == "maximize" else -1.0 for o in spec.objectives]
        self.batches = OptunaBatches(dict(spec.parameters),
                                     [o.direction for o in spec.objectives], make_sampler(spec),
                                     spec.trials, spec.batch)
        self.records: list[TrialRecord] = []
        self._replay(records)

    def _replay(self, records: Sequence[TrialRecord]) -> None:
        archived = {r.number: r for r in records}
        while archived and not self.done:
            batch = self.ask()
            found = [t for t in batch if t.number in archived]
            for trial in found:
                record = archived.pop(trial.number)
                self._tell_record(record)
            if len(found) < len(batch):
                break
        if archived:
            raise ReplayMismatch(f"archived trials {sorted(archived)} do not follow the trials "
                                 "asked before them")

    @property
    def done(self) -> bool:
        return self.batches.done

    def ask(self) -> list[Trial]:
        """Trials to evaluate next (the open batch's untold ones); [] when done."""
        return self.batches.ask()

    def tell(self, number: int, outcome: OptimizeOutcome | None,
             error: str | None = None) -> TrialRecord:
        """Record trial `number`'s outcome (None or non-finite: the trial failed)."""
        params = self.batches.params_of(number)
        if outcome is None or not outcome.finite:
            nan = (math.nan,)
            record = TrialRecord(number, params, "failed",
                                 outcome.values if outcome else nan * len(self.signs),
                                 outcome.constraints if outcome else
                                 nan * len(self.spec.constraints), "optimize",
                                 error or "a quantity is not finite")
        else:
            record = TrialRecord(number, params, "complete", outcome.values,
                                 outcome.constraints, "optimize")
        self._tell_record(record)
        return record

    def _tell_record(self, record: TrialRecord) -> None:
        ok = record.state == "complete"
        self.batches.tell(record, list(record.values) if ok else None,
                          violations(self.spec, record.constraints) if ok else ())
        self.records.append(record)

    def feasible(self, records: Sequence[TrialRecord] | None = None) -> list[TrialRecord]:
        """Completed trials (of `records`, default all) meeting every constraint, in order."""
        return sorted((r for r in (self.records if records is None else records)
                       if r.state == "complete"
                       and all(v <= 0 for v in violations(self.spec, r.constraints))),
                      key=lambda r: r.number)

    def best(self, records: Sequence[TrialRecord] | None = None) -> list[TrialRecord]:
        """The best feasible trial (one objective) or the Pareto front (several), of `records`
        (default: every trial told so far)."""
        ok = self.feasible(records)
        if not ok:
            return []
        if len(self.signs) == 1:
            return [max(ok, key=lambda r: (self.signs[0] * r.values[0], -r.number))]
        distinct = {r.values: r for r in reversed(ok)}  # a design sampled twice counts once
        return pareto_front(sorted(distinct.values(), key=lambda r: r.number), self.signs)

    def summary(self) -> dict[str, Any]:
        """The results document's `optimization` block, without variant results."""
        best = self.best()
        return {
            "kind": "optimize",
            "objectives": [{"quantity": o.quantity, "direction": o.direction,
                            "bands_hz": o.bands_hz} for o in self.spec.objectives],
            "constraints": [{"quantity": name, "min": lim.min, "max": lim.max,
                             "bands_hz": lim.bands_hz}
                            for name, lim in self.spec.constraint_items()],
            "trials_done": len(self.records), "trials": self.spec.trials,
            "best": best[0].to_json() if len(self.signs) == 1 and best else None,
            "pareto_front": [r.number for r in best] if len(self.signs) > 1 else None,
            "best_numbers": [r.number for r in best],
            "trial_records": [r.to_json() for r in sorted(self.records, key=lambda r: r.number)],
        }
