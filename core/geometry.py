"""Track layout: support positions, absorber centres and station positions (m)."""

from __future__ import annotations

import math

import numpy as np

from core.params import Track


def support_positions(track: Track) -> np.ndarray:
    """Positions z_n = n D, n = -Ns..Ns (m)."""
    ns = track.sleepers_each_side
    return np.arange(-ns, ns + 1) * track.sleeper_spacing


def tiling_pitch(track: Track) -> float:
    """Distance (m) between tiled absorber centres: the smallest whole number of bays >= length."""
    if track.absorber is None:
        raise ValueError("track.absorber is None: no absorbers to tile")
    bays = math.ceil(track.absorber.length / track.sleeper_spacing - 1e-9)
    return bays * track.sleeper_spacing


def absorber_centres(track: Track) -> np.ndarray:
    """Absorber centres (m), sorted.

    Default (absorber.centres is None): centred on sleepers, one every `tiling_pitch` (for the
    paper's 1.2 m absorber: every even sleeper z = 0, +-2D, ...), out to the outermost support.
    Explicit centres must keep the bars from overlapping (centres at least one length apart).
    """
    ab = track.absorber
    if ab is None:
        return np.zeros(0)
    if ab.centres is None:
        pitch = tiling_pitch(track)
        n = int(math.floor(track.supported_half_length / pitch + 1e-9))
        return np.arange(-n, n + 1) * pitch
    c = np.sort(np.asarray(ab.centres, dtype=float))
    if c.size and np.any(np.diff(c) < ab.length * (1 - 1e-9)):
        raise ValueError(
            f"absorber.centres: absorbers of length {ab.length} m overlap; centres must be at "
            f"least {ab.length} m apart"
        )
    return c


def station_positions(track: Track) -> np.ndarray:
    """Absolute positions (m) of the absorber stations, shape (Ma, Mp)."""
    ab = track.absorber
    if ab is None:
        return np.zeros((0, 0))
    local = np.asarray(ab.station_positions()) - 0.5 * ab.length
    return absorber_centres(track)[:, None] + local[None, :]
