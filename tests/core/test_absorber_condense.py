"""Condensing an absorber onto its stations: the even/odd split of a mirror-symmetric absorber
against the full balance, and both against the balance equations they solve."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from core import absorber_kernels, bars
from core.params import Absorber

HZ = np.array([1.0, 40.0, 697.0, 3000.0, 20000.0])

ABSORBERS = {
    "paper (8)": Absorber(),
    "odd (7)": Absorber(length=0.8, station_spacing=0.1, stations=7),
    "one": Absorber(stations=1),
    "two": Absorber(stations=2, station_spacing=0.5),
    "rigid": Absorber(model="rigid"),
    "fine (500, LAPACK)": Absorber(length=0.5, station_spacing=0.001),
    "fine odd (499, LAPACK)": Absorber(length=0.5, station_spacing=0.001, stations=499),
}


def _balance(name):
    ab = ABSORBERS[name]
    xs = np.asarray(ab.station_positions())
    w = 2 * np.pi * HZ
    b1, b2 = (bars.receptance(b, ab.length, w, xs, xs, ab.model) for b in (ab.bottom, ab.upper))
    c = 1 + 1j * ab.loss_factor
    return b1, b2, ab.k1 * c, ab.k2 * c, ab.k3_value * c


@pytest.mark.parametrize("name", ABSORBERS)
def test_mirror_split_solves_the_full_balance(name):
    b1, b2, k1, k2, k3 = _balance(name)
    mp = b1.shape[1]
    stiff, loads = absorber_kernels.condense_stations(b1, b2, k1, k2, k3, mirror=True)
    full_stiff, full_loads = absorber_kernels.condense_stations(b1, b2, k1, k2, k3)
    scale = np.max(np.abs(full_stiff), axis=(1, 2))
    diff = np.max(np.abs(stiff - full_stiff), axis=(1, 2)) / scale
    assert np.all(diff[1:] < 1e-12)  # 1 Hz: both limited by the balance's conditioning
    assert diff[0] < 1e-8
    assert_allclose(stiff, loads[:, 0] + loads[:, 1], rtol=0, atol=0)
    # the balance itself: P1 = K1 (u - B1 P1) + K2 (B2 P2 - B1 P1), P2 likewise, for u = I
    eye = np.eye(mp)
    p1, p2 = loads[:, 0], loads[:, 1]
    r1 = p1 - (k1 * (eye - b1 @ p1) + k2 * (b2 @ p2 - b1 @ p1))
    r2 = p2 - (k3 * (eye - b2 @ p2) + k2 * (b1 @ p1 - b2 @ p2))
    size = np.max(np.abs(loads), axis=(1, 2, 3))
    tol = np.where(HZ < 10, 1e-8, 1e-12)  # 1 Hz: stiff springs on a free mass, ill-conditioned
    assert np.all(np.max(np.abs(r1), axis=(1, 2)) < tol * size)
    assert np.all(np.max(np.abs(r2), axis=(1, 2)) < tol * size)
    # reciprocity: the condensed stiffness is complex symmetric
    assert np.all(np.max(np.abs(stiff - np.swapaxes(stiff, 1, 2)), axis=(1, 2)) < tol * scale)
