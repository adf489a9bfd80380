"""Optuna ask-and-tell in synchronous batches, reproducible from a seed and replayable.

A batch of trials is asked, all of them are evaluated, their results are told in trial-number
order, then the next batch is asked. So the sampler sees the same history, in the same order,
whatever order the workers finish in; and a restart replays the archive (ask a batch, check the
archived parameters are what it asks, tell the archived values) into a fresh study with the same
seed, reaching the optimiser's exact state without recomputing a trial.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import optuna
from optuna.distributions import BaseDistribution, FloatDistribution
from optuna.trial import TrialState as OptunaState

from schemas.design import Bounds
from services.design.trials import ReplayMismatch, Trial, TrialRecord, same_params


class OptunaBatches:
    """An in-memory Optuna study asked `batch` trials at a time, `budget` in all."""

    def __init__(self, parameters: dict[str, Bounds],
                 directions: Sequence[Literal["minimize", "maximize"]],
                 sampler: optuna.samplers.BaseSampler, budget: int, batch: int,
                 stage: str = "optimize", first_number: int = 0) -> None:
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.parameters = parameters
        self.distributions: dict[str, BaseDistribution] = {
            p: FloatDistribution(b.low, b.high, log=b.log) for p, b in parameters.items()}
        self.study = optuna.create_study(directions=directions, sampler=sampler)
        self.budget, self.batch, self.stage = budget, batch, stage
        self.first_number = first_number
        self._open: dict[int, optuna.trial.Trial] = {}
        self._results: dict[int, tuple[TrialRecord, list[float]]] = {}
        self.asked = 0

    @property
    def done(self) -> bool:
        return self.asked >= self.budget and not self._open

    def ask(self) -> list[Trial]:
        """The open batch's trials not yet told, or a new batch; [] once the budget is used."""
        if not self._open:
            for _ in range(min(self.batch, self.budget - self.asked)):
                trial = self.study.ask(self.distributions)
                self._open[self.first_number + self.asked] = trial
                self.asked += 1
        return [Trial(n, {p: float(v) for p, v in t.params.items()}, self.stage)
                for n, t in self._open.items() if n not in self._results]

    def params_of(self, number: int) -> dict[str, float]:
        return {p: float(v) for p, v in self._open[number].params.items()}

    def tell(self, record: TrialRecord, values: list[float] | None,
             violations: Sequence[float] = ()) -> None:
        """Record a finished trial of the open batch (values None: failed); once the batch is
        complete, tell Optuna every trial of it in number order."""
        if record.number not in self._open:
            raise KeyError(f"trial {record.number} is not in the open batch")
        if not same_params(record.params, self.params_of(record.number)):
            raise ReplayMismatch(f"trial {record.number}: archived parameters {record.params} "
                                 f"differ from those asked, {self.params_of(record.number)}")
        if values is not None:  # Optuna 5 constraints: <= 0 feasible, read by the samplers
            for i, v in enumerate(violations):
                self._open[record.number].set_constraint(f"constraint_{i}", v)
        self._results[record.number] = (record, values if values is not None else [])
        if len(self._results) == len(self._open):
            for number in sorted(self._open):
                _, told = self._results[number]
                ok = bool(told) and all(math.isfinite(v) for v in told)
                if ok:
                    self.study.tell(self._open[number], told)
                else:
                    self.study.tell(self._open[number], state=OptunaState.FAIL)
            self._open.clear()
            self._results.clear()
