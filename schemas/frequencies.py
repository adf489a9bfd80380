"""Frequency grids of a study: explicit values, a linear/log range, or one-third-octave centres."""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BeforeValidator, Field, field_validator, model_validator

from schemas.base import MAX_FREQUENCIES, Count, Model, Real, dispatch_form

MIN_FREQUENCY_HZ = 0.1
MAX_FREQUENCY_HZ = 20_000.0
# Nominal one-third-octave centres (31.5, 12.5, 80 Hz ...) lie within 1 % of the exact base-10 ones.
_BAND_TOLERANCE = 0.03

Frequency = Annotated[Real, Field(ge=MIN_FREQUENCY_HZ, le=MAX_FREQUENCY_HZ)]


class FrequencyList(Model):
    """Explicit frequencies, Hz, strictly increasing."""

    values: list[Frequency] = Field(min_length=1, max_length=MAX_FREQUENCIES,
                                    description="frequencies, Hz, strictly increasing")

    @field_validator("values")
    @classmethod
    def _increasing(cls, values: list[float]) -> list[float]:
        for i in range(1, len(values)):
            if values[i] <= values[i - 1]:
                raise ValueError(f"frequencies must be strictly increasing: values[{i}] = "
                                 f"{values[i]} Hz follows {values[i - 1]} Hz")
        return values

    @property
    def count(self) -> int:
        return len(self.values)

    def values_hz(self) -> np.ndarray:
        return np.asarray(self.values, dtype=np.float64)


class FrequencyRange(Model):
    """`count` frequencies from `start` to `stop` (both included), linearly or log spaced."""

    start: Frequency = Field(description="first frequency, Hz")
    stop: Frequency = Field(description="last frequency, Hz")
    count: Count = Field(ge=2, le=MAX_FREQUENCIES, description="number of frequencies")
    spacing: Literal["linear", "log"] = Field("linear", description="linear or logarithmic")

    @model_validator(mode="after")
    def _ordered(self) -> FrequencyRange:
        if not self.stop > self.start:
            raise ValueError(f"stop ({self.stop} Hz) must be above start ({self.start} Hz)")
        return self

    def values_hz(self) -> np.ndarray:
        if self.spacing == "log":
            return np.geomspace(self.start, self.stop, self.count, dtype=np.float64)
        return np.linspace(self.start, self.stop, self.count, dtype=np.float64)


def third_octave_index(frequency_hz: float) -> int:
    """Band number n of the one-third-octave band centred at 1000 * 10^(n/10) Hz nearest to f."""
    return round(10.0 * math.log10(frequency_hz / 1000.0))


def third_octave_centre(index: int) -> float:
    """Exact (base-10) centre frequency, Hz, of one-third-octave band `index` (0 is 1 kHz)."""
    return 1000.0 * 10.0 ** (index / 10.0)


class ThirdOctaveBands(Model):
    """The exact centres 1000 * 10^(n/10) Hz of the one-third-octave bands from lowest to highest.

    Give the bands by their nominal centres (e.g. [50, 5000]); each must be within 3 % of a centre.
    """

    third_octave: list[Frequency] = Field(
        min_length=2, max_length=2, description="[lowest, highest] band centre, Hz (nominal)")

    @field_validator("third_octave")
    @classmethod
    def _bands(cls, bands: list[float]) -> list[float]:
        for f in bands:
            exact = third_octave_centre(third_octave_index(f))
            if abs(f / exact - 1.0) > _BAND_TOLERANCE:
                raise ValueError(f"{f} Hz is not a one-third-octave band centre (nearest: "
                                 f"{exact:.4g} Hz)")
        if third_octave_index(bands[1]) < third_octave_index(bands[0]):
            raise ValueError(f"the highest band ({bands[1]} Hz) is below the lowest ({bands[0]} Hz)")
        return bands

    @property
    def count(self) -> int:
        lo, hi = (third_octave_index(f) for f in self.third_octave)
        return hi - lo + 1

    def values_hz(self) -> np.ndarray:
        lo, hi = (third_octave_index(f) for f in self.third_octave)
        return 1000.0 * 10.0 ** (np.arange(lo, hi + 1, dtype=np.float64) / 10.0)


FREQUENCY_FORMS: tuple[type[Model], ...] = (FrequencyList, FrequencyRange, ThirdOctaveBands)
FrequencyGrid = Annotated[FrequencyList | FrequencyRange | ThirdOctaveBands,
                          BeforeValidator(dispatch_form(FREQUENCY_FORMS, "frequencies"))]
