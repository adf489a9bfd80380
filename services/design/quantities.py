"""The numbers a design study optimises or constrains, from one variant's solved arrays.

Pure (imports only schemas and core): the arrays are `core.solver.Response.arrays()` or the
coordinator's assembled chunks of the same names (`frequency_hz`, `en15461_receptance_sq`,
`energy_rail`; the rolling-noise quantities also `point_receptance` and the bars' energies), on
the variant's whole frequency grid. Band values are those of the results documents' `bands`
(core.bands: the EN 15461 band decay rate from band means of squared transfer mobilities, band
means over linear frequency) over the bands of `schemas.design.grid_bands`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from core import bands as core_bands
from core import metrics
from core.errors import QuantityUnavailable
from core.noise.power import noise_from_arrays
from core.track.geometry import tiling_pitch
from schemas.chunk_check import en15461_squared
from schemas.design import QUANTITIES, CalibrateSpec, OptimizeSpec, grid_bands
from schemas.design_study import frf_indices
from schemas.measured_frf import DB_PER_NEPER, MeasuredFRF
from schemas.noise import NoiseSpec
from schemas.variant import Variant

Arrays = Mapping[str, np.ndarray]


def _array(arrays: Arrays, name: str) -> np.ndarray:
    if name not in arrays:
        raise QuantityUnavailable(f"the solved variant lacks {name!r}; turn its output on")
    return np.asarray(arrays[name], dtype=float)


def band_decay_rates(variant: Variant, arrays: Arrays, bands_hz: Sequence[float]) -> np.ndarray:
    """EN 15461 band decay rate (dB/m) in each band of nominal centre `bands_hz`: the results
    documents' `bands.decay_rate_en15461_db_per_m` (core.bands.band_decay_rate_en15461)."""
    f = _array(arrays, "frequency_hz")
    u2 = en15461_squared(arrays)
    if u2 is None:
        raise QuantityUnavailable("the solved variant lacks 'en15461_receptance' (the receptance "
                                  "at the EN 15461 points); solve it again with this version")
    track, z_force, _ = variant.to_core()
    return np.asarray(core_bands.band_decay_rate_en15461(
        f, u2, metrics.en15461_points(track, z_force), np.asarray(bands_hz, dtype=float),
        squared=True), dtype=float)


def energy_reduction_db(frequency_hz: np.ndarray, energy_bare: np.ndarray,
                        energy: np.ndarray, bands_hz: Sequence[float]) -> float:
    """10 log10(sum of band-mean bare rail energies / the same for the design), dB.

    The project's noise estimate (physics.md section 4): rail radiation scales with the rail's
    mean-square velocity, every band weighted equally (a pink force spectrum, no A-weighting).
    """
    centres = np.asarray(bands_hz, dtype=float)
    return metrics.overall_noise_reduction_db(core_bands.band_mean(frequency_hz, energy_bare,
                                                                   centres),
                                              core_bands.band_mean(frequency_hz, energy, centres))


def absorber_mass_per_metre(variant: Variant) -> float:
    """Mass (kg) of the absorbers' two bars per metre of rail; 0 for the bare track.

    Tiled absorbers: one absorber's mass over the tiling pitch; explicit centres: their total
    mass over the supported length.
    """
    track, _, _ = variant.to_core()
    ab = track.absorber
    if ab is None:
        return 0.0
    mass = (ab.bottom.mass_per_length + ab.upper.mass_per_length) * ab.length
    if ab.centres is None:
        return mass / tiling_pitch(track)
    return mass * len(ab.centres) / (2 * track.supported_half_length)


def total_dba(variant: Variant, arrays: Arrays, noise: NoiseSpec, bare: bool = False) -> float:
    """Rolling noise per wheel, dB(A) re 1 pW (core.noise) of the variant's track, or of the same
    track without absorber when `bare` (then `arrays` are the bare track's)."""
    track = variant.to_core()[0]
    if bare:
        track = dataclasses.replace(track, absorber=None)
    bars = track.absorber is not None
    return noise_from_arrays(
        _array(arrays, "frequency_hz"), np.asarray(arrays["point_receptance"]),
        _array(arrays, "energy_rail"), _array(arrays, "energy_bottom") if bars else None,
        _array(arrays, "energy_upper") if bars else None, track, noise.to_core()).total_dba


def quantity(name: str, variant: Variant, arrays: Arrays, bands_hz: Sequence[float] | None = None,
             bare: Arrays | None = None, noise: NoiseSpec | None = None) -> float:
    """The value of quantity `name` (schemas.design.QUANTITIES) for one solved variant.

    bands_hz: [lowest, highest] nominal band centre (default: every band of the grid).
    bare: the arrays of the same track without absorber (for the energy reductions).
    noise: the study's noise group (for total_dba and noise_reduction_dba).
    """
    if name not in QUANTITIES:
        raise QuantityUnavailable(f"unknown quantity {name!r}; valid: {', '.join(QUANTITIES)}")
    if name == "absorber_mass_per_metre":
        return absorber_mass_per_metre(variant)
    if QUANTITIES[name].noise:
        if noise is None:
            raise QuantityUnavailable(f"{name} needs the study's noise group")
        if name == "total_dba":
            return total_dba(variant, arrays, noise)
        if bare is None:
            raise QuantityUnavailable(f"{name} needs the bare track's arrays")
        return total_dba(variant, bare, noise, bare=True) - total_dba(variant, arrays, noise)
    f = _array(arrays, "frequency_hz")
    bands = grid_bands(f, None if bands_hz is None else list(bands_hz))
    if name in ("rail_energy_reduction_db", "noise_reduction_db"):
        if bare is None:
            raise QuantityUnavailable(f"{name} needs the bare track's arrays")
        fb = _array(bare, "frequency_hz")
        if fb.shape != f.shape or not np.allclose(fb, f, rtol=1e-12, atol=0):
            raise QuantityUnavailable(f"{name}: the bare track was solved on other frequencies")
        return energy_reduction_db(f, _array(bare, "energy_rail"), _array(arrays, "energy_rail"),
                                   bands)
    if name == "decay_rate_iso3095_margin_db_per_m":
        bands = [b for b in bands if int(round(b)) in metrics.ISO3095_LIMIT]
        limit = np.array([metrics.ISO3095_LIMIT[int(round(b))] for b in bands])
        return float(np.min(band_decay_rates(variant, arrays, bands) - limit)) if bands else \
            math.nan
    dr = band_decay_rates(variant, arrays, bands)
    if name == "decay_rate_en15461_band_mean":
        return float(np.mean(dr))
    return float(np.min(dr))  # decay_rate_en15461_band_min


@dataclass(frozen=True)
class OptimizeOutcome:
    """One optimise trial's numbers: objective values and constraint quantities, in order."""

    values: tuple[float, ...]
    constraints: tuple[float, ...]

    @property
    def finite(self) -> bool:
        return all(math.isfinite(v) for v in (*self.values, *self.constraints))


def optimize_outcome(spec: OptimizeSpec, variant: Variant, arrays: Arrays,
                     bare: Arrays | None = None, noise: NoiseSpec | None = None
                     ) -> OptimizeOutcome:
    """Objective and constraint quantities of one solved trial variant (`noise`: the study's
    noise group, for the rolling-noise quantities)."""
    values = tuple(quantity(o.quantity, variant, arrays, o.bands_hz, bare, noise)
                   for o in spec.objectives)
    constraints = tuple(quantity(name, variant, arrays, limits.bands_hz, bare, noise)
                        for name, limits in spec.constraint_items())
    return OptimizeOutcome(values, constraints)


def frf_log_values(h: np.ndarray, fit_phase: bool) -> np.ndarray:
    """What an FRF fit compares: 20 log10 |H| (dB re the FRF's unit) per point and frequency,
    then (with fit_phase) its phase in radians times 8.686 dB (the complex log, in dB).
    h (points, frequencies) complex."""
    mag = 20 * np.log10(np.abs(h)).ravel()
    if not fit_phase:
        return mag
    return np.concatenate([mag, DB_PER_NEPER * np.angle(h).ravel()])


def model_frf(variant: Variant, arrays: Arrays, frf: MeasuredFRF) -> np.ndarray:
    """The model's FRFs (points, frequencies) at the measured positions and frequencies, in the
    measured quantity (receptance m/N, mobility m/s/N, accelerance m/s^2/N)."""
    if "transfer_receptance" not in arrays:
        raise QuantityUnavailable("the solved variant lacks 'transfer_receptance'")
    fi, zi = frf_indices(_array(arrays, "frequency_hz"), variant.outputs.transfer_z, frf)
    rows = [i for i in fi if i is not None]
    cols = [i for i in zi if i is not None]
    if len(rows) < len(fi) or len(cols) < len(zi):
        raise QuantityUnavailable("the solved variant lacks a measured frequency or position")
    u = np.asarray(arrays["transfer_receptance"])[np.ix_(rows, cols)].T  # (points, frequencies)
    omega = 2 * np.pi * np.asarray(frf.frequency_hz)
    power = {"receptance": 0, "mobility": 1, "accelerance": 2}[frf.quantity]
    return u * (1j * omega[None, :]) ** power


def calibrate_outcome(spec: CalibrateSpec, variant: Variant,
                      arrays: Arrays) -> tuple[float, ...]:
    """The model values a calibration fits: EN 15461 band decay rates (dB/m) at the measured
    bands, or the measured FRFs' `frf_log_values` (dB)."""
    frf = spec.measured.frf
    if frf is not None:
        return tuple(float(v) for v in frf_log_values(model_frf(variant, arrays, frf),
                                                      frf.fit_phase))
    assert spec.measured.decay_rate_en15461 is not None
    return tuple(float(v) for v in band_decay_rates(
        variant, arrays, spec.measured.decay_rate_en15461.nominal_hz))
