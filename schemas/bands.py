"""The `bands` block of a results document: one-third-octave band values of a variant.

Formed by core.bands from the variant's assembled solver arrays (schemas.results builds the rest
of the document); a public model and builder so that other documents (rolling noise) reuse them.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from core import bands as core_bands
from core import metrics
from schemas.base import Model
from schemas.chunk_check import en15461_squared
from schemas.variant import Variant

Series = list[float | None]


def series(values: np.ndarray, known: np.ndarray) -> list[Any]:
    """JSON list of a real array: None where not `known` or not finite."""
    ok = known & np.isfinite(values)
    if ok.all():
        return values.tolist()
    return [v if k else None for v, k in zip(values.tolist(), ok.tolist(), strict=True)]


BAND_UNITS = {
    "centre_hz": "Hz", "lower_hz": "Hz", "upper_hz": "Hz", "frequencies": "1",
    "decay_rate_en15461_db_per_m": "dB/m", "energy_rail": "m^3/s^2/N^2",
    "energy_bottom_bar": "m^3/s^2/N^2", "energy_upper_bar": "m^3/s^2/N^2",
}


class BandValues(Model):
    """One-third-octave band values of a variant (core.bands), one entry per band of its grid.

    Band means are over linear frequency, by the midpoint rule over the grid's frequencies in the
    band. The EN 15461 band decay rate is 4.343 / sum_n (<|Y(x_n)|^2>_b / <|Y(x_0)|^2>_b) dx_n
    from band means of squared transfer mobilities at the standard's points (`averaged`), not a
    mean of per-frequency decay rates. null where a frequency of the band is not known.
    """

    centre_hz: list[float] = Field(description="nominal band centre, Hz")
    lower_hz: list[float] = Field(description="lower band edge, Hz (exact centre x 10^-0.05)")
    upper_hz: list[float] = Field(description="upper band edge, Hz (exact centre x 10^0.05)")
    frequencies: list[int] = Field(description="grid frequencies inside the band")
    too_few_frequencies: list[bool] = Field(
        description=f"fewer than {core_bands.MIN_FREQUENCIES_PER_BAND} frequencies in the band, "
                    "or the grid starts or stops inside it (more than one mean spacing of the "
                    "band uncovered at an edge): its values do not mean much")
    averaged: Literal["receptance", "mobility", "accelerance"] = Field(
        "mobility", description="the squared transfer function band-averaged for the decay rate")
    decay_rate_en15461_db_per_m: Series | None = Field(
        None, description="EN 15461 band decay rate, dB/m")
    decay_rate_unreliable: list[bool] | None = Field(
        None, description="too few frequencies, not known, or below the limit the measured "
                          "length resolves (2 x 4.343 / x_max)")
    energy_rail: Series | None = Field(None, description="band-mean rail energy, m^3/s^2/N^2")
    energy_bottom_bar: Series | None = Field(None, description="band-mean bottom-bar energy")
    energy_upper_bar: Series | None = Field(None, description="band-mean upper-bar energy")
    units: dict[str, str] = Field(default_factory=lambda: dict(BAND_UNITS))

    @model_validator(mode="after")
    def _lengths(self) -> BandValues:
        n = len(self.centre_hz)
        for name in ("lower_hz", "upper_hz", "frequencies", "too_few_frequencies",
                     "decay_rate_en15461_db_per_m", "decay_rate_unreliable", "energy_rail",
                     "energy_bottom_bar", "energy_upper_bar"):
            values = getattr(self, name)
            if values is not None and len(values) != n:
                raise ValueError(f"bands.{name} has {len(values)} values for {n} bands")
        return self


def band_values(variant: Variant, arrays: Mapping[str, np.ndarray],
                known: np.ndarray) -> dict[str, Any] | None:
    """The `bands` block of a variant from its assembled arrays (nan where not known)."""
    f = variant.frequency_hz
    centres = core_bands.grid_bands(f)
    if centres.size == 0:
        return None
    lo, hi = core_bands.band_limits(centres)
    few = core_bands.too_few_frequencies(f, centres)
    known_band = np.ones(centres.size, dtype=bool)
    for b in range(centres.size):
        known_band[b] = bool(known[(f >= lo[b]) & (f < hi[b])].all())
    out: dict[str, Any] = {
        "centre_hz": centres.tolist(), "lower_hz": lo.tolist(), "upper_hz": hi.tolist(),
        "frequencies": core_bands.band_counts(f, centres).tolist(),
        "too_few_frequencies": few.tolist(), "averaged": "mobility",
        "decay_rate_en15461_db_per_m": None, "decay_rate_unreliable": None,
        "energy_rail": None, "energy_bottom_bar": None, "energy_upper_bar": None,
        "units": dict(BAND_UNITS)}
    u2 = en15461_squared(arrays)
    if variant.outputs.decay_rate_en15461 and u2 is not None:
        track, z_force, _ = variant.to_core()
        x = metrics.en15461_points(track, z_force)
        dr = core_bands.band_decay_rate_en15461(f, u2, x, centres, squared=True)
        out["decay_rate_en15461_db_per_m"] = series(dr, known_band)
        with np.errstate(invalid="ignore"):
            low = ~(dr >= metrics.en15461_reliability_limit(x))
        out["decay_rate_unreliable"] = (few | low | ~known_band).tolist()
    if variant.outputs.energy:
        for key, name in (("energy_rail", "energy_rail"), ("energy_bottom_bar", "energy_bottom"),
                          ("energy_upper_bar", "energy_upper")):
            if name in arrays and (key == "energy_rail" or variant.parameters.absorber):
                out[key] = series(core_bands.band_mean(f, arrays[name], centres), known_band)
    return out
