"""One-third-octave band values as EN 15461 forms them: band grids, band means, band decay rates.

A band of nominal centre `n` runs from fc 10^-0.05 to fc 10^+0.05 Hz around its exact base-10
centre fc (`core.metrics.exact_third_octave`). A band mean is the mean over linear frequency,

    <X>_b = 1 / (f_hi - f_lo) * integral over the band of X(f) df,

which is what a constant-bandwidth (FFT) analyser gives when its lines in the band are summed; it
is taken by the midpoint rule over the grid's frequencies inside the band (each frequency weighs
the part of the band nearer to it than to its neighbours in the band: `band_weights`).

The EN 15461 band decay rate is formed from band means of squared transfer functions, never from a
per-frequency decay rate:

    DR_b = 4.343 / sum_n (<|Y(x_n)|^2>_b / <|Y(x_0)|^2>_b) dx_n       (dB/m)

with Y the transfer mobility (m/s/N) from the load to the point x_n (m) and dx_n the weights of
`core.metrics.en15461_weights`. Mobility, receptance and accelerance give the same ratio at one
frequency but not within a band (they weigh the band's frequencies by omega^0, omega^2, omega^4):
`quantity` says which is averaged; the default is mobility, as the issue's and rolland's
TrackDecayRate.

Used by the results documents (`variants[i].bands`), design quantities, calibration, plots and
the rolling-noise chain: these are the public names.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Literal

import numpy as np

from core import metrics

# Both counts from benchmarks/band_convergence.py: the paper's track, bare and with the 1.2 m
# absorber, forced above a sleeper, k log-spaced frequencies per band (50 Hz - 5 kHz) against 400
# lines per band; worst band error of the band decay rate / band rail energy, bare track (the
# pinned-pinned band at 1 kHz is the hardest): k = 8: 3.3 % / 9.9 %; 12: 2.5 % / 4.5 %;
# 16: 1.7 % / 2.0 %; 24: 0.66 % / 0.35 % (with the absorber 0.09 % / 0.10 % at k = 24).
#: A band holding fewer frequencies than this is flagged `too_few_frequencies` (below it some band
#: of the paper's tracks is more than 5 % off its band integral).
MIN_FREQUENCIES_PER_BAND = 12
#: Frequencies per band suggested for `{"third_octave": [lo, hi], "per_band": k}` grids: the
#: smallest count that keeps every band value of the paper's tracks within 1 % of the integral.
DEFAULT_PER_BAND = 24
HALF_BAND_DECADES = 0.05  # a band spans exact centre * 10^(+-0.05)

Quantity = Literal["receptance", "mobility", "accelerance"]
_POWER = {"receptance": 0, "mobility": 1, "accelerance": 2}


def band_limits(nominal_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) band edges, Hz, of the bands of nominal centres `nominal_hz`."""
    fc = metrics.exact_third_octave(np.atleast_1d(np.asarray(nominal_hz, dtype=float)))
    return fc * 10**-HALF_BAND_DECADES, fc * 10**HALF_BAND_DECADES


def per_band_frequencies(lowest_hz: float, highest_hz: float, per_band: int) -> np.ndarray:
    """`per_band` frequencies (Hz) inside every band from nominal `lowest_hz` to `highest_hz`.

    Log-spaced and symmetric about each exact centre: fc 10^(0.1 ((j + 1/2) / k - 1/2)),
    j = 0..k-1, so each takes an equal share of the band in log frequency and none sits on an
    edge two bands share. Strictly increasing across bands.
    """
    k = int(per_band)
    if k < 1:
        raise ValueError(f"per_band must be at least 1, got {per_band}")
    fc = metrics.exact_third_octave(metrics.third_octave_centres(lowest_hz, highest_hz))
    offsets = 2 * HALF_BAND_DECADES * ((np.arange(k) + 0.5) / k - 0.5)
    return (fc[:, None] * 10 ** offsets[None, :]).ravel()


def _inside(f: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return (f >= lo) & (f < hi)


def band_weights(frequency_hz: np.ndarray, nominal_hz: np.ndarray) -> np.ndarray:
    """(nb, nf) midpoint-rule weights of the band mean: row b sums to 1 over the frequencies
    inside band b (its linear-frequency share of the band), 0 elsewhere; a band without any
    frequency has a row of zeros. `frequency_hz` strictly increasing, Hz. Read-only: the same
    grid and bands give the same (cached) array."""
    f = np.ascontiguousarray(frequency_hz, dtype=float)
    n = np.ascontiguousarray(nominal_hz, dtype=float)
    return _band_weights(f.tobytes(), n.tobytes())


@lru_cache(maxsize=64)
def _band_weights(f_bytes: bytes, nominal_bytes: bytes) -> np.ndarray:
    f = np.frombuffer(f_bytes, dtype=float)
    lo, hi = band_limits(np.frombuffer(nominal_bytes, dtype=float))
    w = np.zeros((lo.size, f.size))
    for b in range(lo.size):
        idx = np.flatnonzero(_inside(f, lo[b], hi[b]))
        if idx.size == 0:
            continue
        fb = f[idx]
        edges = np.concatenate([[lo[b]], 0.5 * (fb[1:] + fb[:-1]), [hi[b]]])
        w[b, idx] = np.diff(edges) / (hi[b] - lo[b])
    w.setflags(write=False)
    return w


def band_counts(frequency_hz: np.ndarray, nominal_hz: np.ndarray) -> np.ndarray:
    """(nb,) number of frequencies inside each band."""
    f = np.asarray(frequency_hz, dtype=float)
    lo, hi = band_limits(nominal_hz)
    return np.array([int(np.count_nonzero(_inside(f, a, b))) for a, b in zip(lo, hi,
                                                                            strict=True)])


def too_few_frequencies(frequency_hz: np.ndarray, nominal_hz: np.ndarray) -> np.ndarray:
    """(nb,) True where a band's frequencies cannot give its band mean: it holds fewer than
    MIN_FREQUENCIES_PER_BAND of them, or they leave more than one mean spacing of the band
    uncovered at an edge (the grid starts or stops inside the band)."""
    f = np.asarray(frequency_hz, dtype=float)
    lo, hi = band_limits(nominal_hz)
    out = np.ones(lo.size, dtype=bool)
    for b in range(lo.size):
        fb = f[_inside(f, lo[b], hi[b])]
        if fb.size < MIN_FREQUENCIES_PER_BAND:
            continue
        spacing = (hi[b] - lo[b]) / fb.size
        out[b] = bool(fb[0] - lo[b] > spacing or hi[b] - fb[-1] > spacing)
    return out


def grid_bands(frequency_hz: np.ndarray) -> np.ndarray:
    """Nominal centres (Hz) of the bands that hold at least one frequency of the grid."""
    nominal = metrics.NOMINAL_THIRD_OCTAVES.astype(float)
    return nominal[band_counts(frequency_hz, nominal) > 0]


def band_mean(frequency_hz: np.ndarray, values: np.ndarray,
              nominal_hz: np.ndarray) -> np.ndarray:
    """(nb, ...) band means <values>_b (linear in frequency; pass energies, not levels).

    nan for a band without frequencies or with a non-finite value inside it.
    """
    v = np.asarray(values)
    w = band_weights(frequency_hz, nominal_hz)
    flat = v.reshape(v.shape[0], -1)
    finite = np.isfinite(flat)
    # one product for every band; a non-finite value is kept out of it (0 * nan is nan) and
    # makes nan only the bands that hold it
    out = w @ (flat if finite.all() else np.where(finite, flat, 0))
    out = out.astype(np.result_type(flat, float), copy=False)
    inside = w > 0
    out[~inside.any(axis=1)] = np.nan
    if not finite.all():
        out[(inside.astype(float) @ (~finite).astype(float)) > 0] = np.nan
    return out.reshape((w.shape[0],) + v.shape[1:])


def receptance_squared(u: np.ndarray) -> np.ndarray:
    """|u|^2 of receptances `u` (m/N), m^2/N^2: all the band procedure needs of them (what
    workers send instead of the complex values, half the bytes)."""
    return np.abs(np.asarray(u)) ** 2


def squared_transfer(frequency_hz: np.ndarray, u: np.ndarray,
                     quantity: Quantity = "mobility", *, squared: bool = False) -> np.ndarray:
    """|Y|^2 of the receptances `u` (nf, ...) m/N as `quantity`: receptance |u|^2,
    mobility |omega u|^2, accelerance |omega^2 u|^2. `squared`: `u` holds |u|^2 already
    (`receptance_squared`; the result is bitwise the same)."""
    if quantity not in _POWER:
        raise ValueError(f"quantity must be one of {', '.join(_POWER)}, got {quantity!r}")
    omega = 2 * np.pi * np.asarray(frequency_hz, dtype=float)
    u = np.asarray(u)
    scale = omega.reshape((-1,) + (1,) * (u.ndim - 1)) ** (2 * _POWER[quantity])
    return scale * (u if squared else receptance_squared(u))


def band_decay_rate_en15461(frequency_hz: np.ndarray, u: np.ndarray, x: np.ndarray,
                            nominal_hz: np.ndarray,
                            quantity: Quantity = "mobility", *,
                            squared: bool = False) -> np.ndarray:
    """(nb,) EN 15461 band decay rates, dB/m, from transfer receptances.

    u (nf, n) complex, m/N: receptance at the points x (n,) m from the load (x[0] = 0, the load
    point), or with `squared` its |u|^2 (m^2/N^2); frequencies in Hz. DR_b = 4.343 / sum_n
    (<|Y_n|^2>_b / <|Y_0|^2>_b) dx_n, the band means of the module docstring. nan where a band
    has no frequency or a non-finite value.
    """
    x = np.asarray(x, dtype=float)
    y2 = band_mean(frequency_hz, squared_transfer(frequency_hz, u, quantity, squared=squared),
                   nominal_hz)
    with np.errstate(invalid="ignore", divide="ignore"):
        return 4.343 / ((y2 / y2[:, :1]) @ metrics.en15461_weights(x))
