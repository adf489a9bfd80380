"""Compiled condensation of one absorber onto its rail stations, per frequency (numba).

The two bars' load balance (2 Mp x 2 Mp, see `core.absorber.condense`) is assembled, factorised
and solved per frequency in one pass, with the rail stiffness formed in the same loop: for the
usual few stations numpy spent most of its time on per-call overhead and temporaries of
(nf, 2Mp, 2Mp) arrays. Many stations (the 1 mm fine absorber) keep LAPACK, whose
blocked factorisation wins there.
"""

from __future__ import annotations

import numba
import numpy as np

from core.segment_kernels import _lu, _lu_solve

MAX_COMPILED_STATIONS = 16  # above this, the batched LAPACK solve is faster


@numba.njit(cache=True, nogil=True)
def _condense(b1, b2, k1, k2, k3, stiff, loads, bad):  # pragma: no cover - compiled
    nf, mp = b1.shape[0], b1.shape[1]
    n = 2 * mp
    s = np.empty((n, n), dtype=np.complex128)
    x = np.empty((n, mp), dtype=np.complex128)
    piv = np.empty(n, dtype=np.int64)
    for f in range(nf):
        for i in range(mp):
            for j in range(mp):
                d = 1.0 if i == j else 0.0
                s[i, j] = d + (k1 + k2) * b1[f, i, j]
                s[i, mp + j] = -k2 * b2[f, i, j]
                s[mp + i, j] = -k2 * b1[f, i, j]
                s[mp + i, mp + j] = d + (k2 + k3) * b2[f, i, j]
                x[i, j] = k1 if i == j else 0.0
                x[mp + i, j] = k3 if i == j else 0.0
        if not _lu(s, piv):
            bad[f] = True
        _lu_solve(s, piv, x)
        for i in range(mp):
            for j in range(mp):
                loads[f, 0, i, j] = x[i, j]
                loads[f, 1, i, j] = x[mp + i, j]
                stiff[f, i, j] = x[i, j] + x[mp + i, j]


def condense_stations(
    b1: np.ndarray, b2: np.ndarray, k1: complex, k2: complex, k3: complex
) -> tuple[np.ndarray, np.ndarray]:
    """Rail stiffness (nf, Mp, Mp) and net bar loads (nf, 2, Mp, Mp) per rail displacement.

    b1, b2 (nf, Mp, Mp): bottom and upper bar receptance between the stations (m/N); k1, k2, k3
    the complex spring stiffnesses (N/m). Loads L solve
    [[I + (K1 + K2) B1, -K2 B2], [-K2 B1, I + (K2 + K3) B2]] L = [K1 I; K3 I]; the stiffness is
    L1 + L2. (The bars' displacements B L are formed only for the rail displacements asked for:
    `core.absorber.station_response`.)
    """
    nf, mp = b1.shape[0], b1.shape[1]
    stiff = np.empty((nf, mp, mp), dtype=np.complex128)
    loads = np.empty((nf, 2, mp, mp), dtype=np.complex128)
    if mp > MAX_COMPILED_STATIONS:
        eye = np.eye(mp)
        s = np.empty((nf, 2 * mp, 2 * mp), dtype=complex)
        s[:, :mp, :mp] = eye + (k1 + k2) * b1
        s[:, :mp, mp:] = -k2 * b2
        s[:, mp:, :mp] = -k2 * b1
        s[:, mp:, mp:] = eye + (k2 + k3) * b2
        rhs = np.concatenate(
            [np.broadcast_to(k1 * eye, b1.shape), np.broadcast_to(k3 * eye, b1.shape)], axis=1
        )
        lo = np.linalg.solve(s, rhs)  # (nf, 2Mp, Mp)
        loads[:, 0], loads[:, 1] = lo[:, :mp], lo[:, mp:]
        np.add(loads[:, 0], loads[:, 1], out=stiff)
        return stiff, loads
    bad = np.zeros(nf, dtype=np.bool_)
    _condense(
        np.ascontiguousarray(b1, dtype=np.complex128),
        np.ascontiguousarray(b2, dtype=np.complex128),
        complex(k1),
        complex(k2),
        complex(k3),
        stiff,
        loads,
        bad,
    )
    return stiff, loads
