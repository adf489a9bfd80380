"""Compiled banded solves for the fine-station absorber (numba).

A cell holding an absorber with many stations is, with the bars' own DOFs kept beside the rail's,
a banded matrix (DOFs ordered along the rail) plus, for the rigid bar model, a few dense border
DOFs (the bars' two modal coordinates) coupling every station. `assemble` scatters the cell's
entries into band storage, the border blocks, the boundary columns and the boundary rows;
`solve_bordered` factorises the band by LU with partial pivoting within the band (LINPACK
`gbfa` style: each row interchange and elimination applied in turn) and eliminates the border by
its Schur complement. Cost per frequency: n kl (kl + ku) for n DOFs, bandwidths kl, ku.
"""

from __future__ import annotations

import numba
import numpy as np

from core.segment_kernels import _lu, _lu_solve


@numba.njit(cache=True, nogil=True)
def _assemble(rows, cols, vals, g2i, nb, kl, ab, cb, db, eb, rhs, kbi, kbb):  # pragma: no cover
    nf, ne = vals.shape
    for f in range(nf):
        for e in range(ne):
            r = g2i[rows[e]]
            c = g2i[cols[e]]
            v = vals[f, e]
            if r >= 0 and c >= 0:
                if r < nb and c < nb:
                    ab[f, r, c - r + kl] += v
                elif r < nb:
                    cb[f, r, c - nb] += v
                elif c < nb:
                    db[f, r - nb, c] += v
                else:
                    eb[f, r - nb, c - nb] += v
            elif r >= 0:
                rhs[f, r, -1 - c] += v
            elif c >= 0:
                kbi[f, -1 - r, c] += v
            else:
                kbb[f, -1 - r, -1 - c] += v


def assemble(
    rows: np.ndarray,
    cols: np.ndarray,
    vals: np.ndarray,
    g2i: np.ndarray,
    n_band: int,
    n_border: int,
    kl: int,
    ku: int,
    n_rhs: int,
    n_boundary: int,
):
    """Scatter COO entries (summing duplicates) into the blocks of a bordered banded system.

    rows, cols (ne,) global DOF indices; vals (nf, ne); g2i maps a global DOF to its internal
    index (0..n_band-1 band, n_band.. border) or to -1 - b for boundary DOF b. Returns band
    storage ab (nf, n_band, 2 kl + ku + 1) (entry (i, j) at ab[:, i, j - i + kl]), border blocks
    C (nf, n_band, n_border), D (nf, n_border, n_band), E (nf, n_border, n_border), right-hand
    sides (nf, n_int, n_rhs) holding the boundary columns K_ib first, the boundary rows
    K_bi (nf, n_boundary, n_int) and K_bb (nf, n_boundary, n_boundary).
    """
    nf = vals.shape[0]
    n_int = n_band + n_border
    c = np.complex128
    ab = np.zeros((nf, n_band, 2 * kl + ku + 1), dtype=c)
    cb = np.zeros((nf, n_band, n_border), dtype=c)
    db = np.zeros((nf, n_border, n_band), dtype=c)
    eb = np.zeros((nf, n_border, n_border), dtype=c)
    rhs = np.zeros((nf, n_int, n_rhs), dtype=c)
    kbi = np.zeros((nf, n_boundary, n_int), dtype=c)
    kbb = np.zeros((nf, n_boundary, n_boundary), dtype=c)
    _assemble(
        np.ascontiguousarray(rows, dtype=np.int64),
        np.ascontiguousarray(cols, dtype=np.int64),
        np.ascontiguousarray(vals, dtype=c),
        np.ascontiguousarray(g2i, dtype=np.int64),
        n_band,
        kl,
        ab,
        cb,
        db,
        eb,
        rhs,
        kbi,
        kbb,
    )
    return ab, cb, db, eb, rhs, kbi, kbb


@numba.njit(cache=True, nogil=True)
def _band_lu(a, kl, ku, piv):  # pragma: no cover - compiled
    """In place: a (n, 2kl+ku+1) band rows -> multipliers and U; False if a pivot is 0."""
    n = a.shape[0]
    ok = True
    for c in range(n):
        last = min(n - 1, c + kl)
        p = c
        best = abs(a[c, kl].real) + abs(a[c, kl].imag)
        for r in range(c + 1, last + 1):
            v = a[r, c - r + kl]
            m = abs(v.real) + abs(v.imag)
            if m > best:
                best, p = m, r
        piv[c] = p
        jmax = min(n - 1, c + kl + ku)
        if p != c:
            for j in range(c, jmax + 1):
                t = a[c, j - c + kl]
                a[c, j - c + kl] = a[p, j - p + kl]
                a[p, j - p + kl] = t
        d = a[c, kl]
        if d == 0 or not (np.isfinite(d.real) and np.isfinite(d.imag)):
            ok = False
            continue
        inv = 1.0 / d
        for r in range(c + 1, last + 1):
            m = a[r, c - r + kl] * inv
            a[r, c - r + kl] = m
            if m != 0:
                for j in range(c + 1, jmax + 1):
                    a[r, j - r + kl] -= m * a[c, j - c + kl]
    return ok


@numba.njit(cache=True, nogil=True)
def _band_lu_solve(a, kl, ku, piv, b):  # pragma: no cover - compiled
    """Solve in place for the columns of b (n, k) given _band_lu's factors."""
    n, k = b.shape
    for c in range(n):
        p = piv[c]
        if p != c:
            for j in range(k):
                t = b[c, j]
                b[c, j] = b[p, j]
                b[p, j] = t
        for r in range(c + 1, min(n - 1, c + kl) + 1):
            m = a[r, c - r + kl]
            if m != 0:
                for j in range(k):
                    b[r, j] -= m * b[c, j]
    for i in range(n - 1, -1, -1):
        for jj in range(i + 1, min(n - 1, i + kl + ku) + 1):
            u = a[i, jj - i + kl]
            if u != 0:
                for j in range(k):
                    b[i, j] -= u * b[jj, j]
        inv = 1.0 / a[i, kl]
        for j in range(k):
            b[i, j] *= inv


@numba.njit(cache=True, nogil=True)
def _solve_bordered(ab, cb, db, eb, rhs, kl, ku, bad):  # pragma: no cover - compiled
    nf, n = ab.shape[0], ab.shape[1]
    nbd = eb.shape[1]
    k = rhs.shape[2]
    piv = np.empty(max(n, 1), dtype=np.int64)
    y = np.empty((n, nbd + k), dtype=np.complex128)
    s = np.empty((nbd, nbd), dtype=np.complex128)
    z = np.empty((nbd, k), dtype=np.complex128)
    pz = np.empty(max(nbd, 1), dtype=np.int64)
    for f in range(nf):
        ok = _band_lu(ab[f], kl, ku, piv)
        for i in range(n):
            for j in range(nbd):
                y[i, j] = cb[f, i, j]
            for j in range(k):
                y[i, nbd + j] = rhs[f, i, j]
        if n:
            _band_lu_solve(ab[f], kl, ku, piv, y)
        if nbd:
            for i in range(nbd):
                for j in range(nbd):
                    acc = eb[f, i, j]
                    for m in range(n):
                        acc -= db[f, i, m] * y[m, j]
                    s[i, j] = acc
                for j in range(k):
                    acc = rhs[f, n + i, j]
                    for m in range(n):
                        acc -= db[f, i, m] * y[m, nbd + j]
                    z[i, j] = acc
            if not _lu(s, pz):
                ok = False
            _lu_solve(s, pz, z)
            for i in range(nbd):
                for j in range(k):
                    rhs[f, n + i, j] = z[i, j]
        for i in range(n):
            for j in range(k):
                acc = y[i, nbd + j]
                for m in range(nbd):
                    acc -= y[i, m] * z[m, j]
                rhs[f, i, j] = acc
        for i in range(n + nbd):
            for j in range(k):
                v = rhs[f, i, j]
                if not (np.isfinite(v.real) and np.isfinite(v.imag)):
                    ok = False
        if not ok:
            bad[f] = True
            rhs[f] = np.nan


def solve_bordered(
    ab: np.ndarray,
    cb: np.ndarray,
    db: np.ndarray,
    eb: np.ndarray,
    rhs: np.ndarray,
    kl: int,
    ku: int,
) -> tuple[np.ndarray, np.ndarray]:
    """x with [[B, C], [D, E]] x = rhs per frequency, B banded (as `assemble` stores it).

    Overwrites ab and rhs (returned as x, (nf, n_band + n_border, k)); NaN and a True mask
    (nf,) where the system (or the band block B on its own) is singular.
    """
    bad = np.zeros(ab.shape[0], dtype=np.bool_)
    _solve_bordered(ab, cb, db, eb, rhs, kl, ku, bad)
    return rhs, bad
