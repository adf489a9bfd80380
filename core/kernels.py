"""Compiled inner loops of the solver (numba): the rail chain solve and the rail energy sum.

Both are scalar 2x2 / 4x4 work in a loop over nodes and frequencies; numpy spends far more on
per-call overhead and temporaries than on arithmetic there, so the loops are compiled instead.
Singular systems (an undamped resonance hit exactly) give NaN at that frequency and a mask, never
an exception for the whole block.
"""

from __future__ import annotations

import numba
import numpy as np

from core.segment_kernels import _lu, _lu_solve


@numba.njit(cache=True, nogil=True)
def _thomas(diag, upper, lower, rhs, out, bad):  # pragma: no cover - compiled
    n, nf = diag.shape[0], diag.shape[1]
    inv = np.empty((n, 2, 2), dtype=np.complex128)
    g = np.empty((n, 2), dtype=np.complex128)
    for f in range(nf):
        a, b, c, d = diag[0, f, 0, 0], diag[0, f, 0, 1], diag[0, f, 1, 0], diag[0, f, 1, 1]
        det = a * d - b * c
        if det == 0 or not np.isfinite(det):
            bad[f] = True
            det = np.nan
        inv[0, 0, 0], inv[0, 0, 1], inv[0, 1, 0], inv[0, 1, 1] = (
            d / det,
            -b / det,
            -c / det,
            a / det,
        )
        g[0, 0], g[0, 1] = rhs[0, f, 0], rhs[0, f, 1]
        for i in range(1, n):
            l00, l01 = lower[i - 1, f, 0, 0], lower[i - 1, f, 0, 1]
            l10, l11 = lower[i - 1, f, 1, 0], lower[i - 1, f, 1, 1]
            m00 = l00 * inv[i - 1, 0, 0] + l01 * inv[i - 1, 1, 0]
            m01 = l00 * inv[i - 1, 0, 1] + l01 * inv[i - 1, 1, 1]
            m10 = l10 * inv[i - 1, 0, 0] + l11 * inv[i - 1, 1, 0]
            m11 = l10 * inv[i - 1, 0, 1] + l11 * inv[i - 1, 1, 1]
            u00, u01 = upper[i - 1, f, 0, 0], upper[i - 1, f, 0, 1]
            u10, u11 = upper[i - 1, f, 1, 0], upper[i - 1, f, 1, 1]
            a = diag[i, f, 0, 0] - (m00 * u00 + m01 * u10)
            b = diag[i, f, 0, 1] - (m00 * u01 + m01 * u11)
            c = diag[i, f, 1, 0] - (m10 * u00 + m11 * u10)
            d = diag[i, f, 1, 1] - (m10 * u01 + m11 * u11)
            det = a * d - b * c
            if det == 0 or not np.isfinite(det):
                bad[f] = True
                det = np.nan
            inv[i, 0, 0], inv[i, 0, 1] = d / det, -b / det
            inv[i, 1, 0], inv[i, 1, 1] = -c / det, a / det
            g[i, 0] = rhs[i, f, 0] - (m00 * g[i - 1, 0] + m01 * g[i - 1, 1])
            g[i, 1] = rhs[i, f, 1] - (m10 * g[i - 1, 0] + m11 * g[i - 1, 1])
        x0 = inv[n - 1, 0, 0] * g[n - 1, 0] + inv[n - 1, 0, 1] * g[n - 1, 1]
        x1 = inv[n - 1, 1, 0] * g[n - 1, 0] + inv[n - 1, 1, 1] * g[n - 1, 1]
        out[n - 1, f, 0], out[n - 1, f, 1] = x0, x1
        for i in range(n - 2, -1, -1):
            r0 = g[i, 0] - (upper[i, f, 0, 0] * x0 + upper[i, f, 0, 1] * x1)
            r1 = g[i, 1] - (upper[i, f, 1, 0] * x0 + upper[i, f, 1, 1] * x1)
            x0 = inv[i, 0, 0] * r0 + inv[i, 0, 1] * r1
            x1 = inv[i, 1, 0] * r0 + inv[i, 1, 1] * r1
            out[i, f, 0], out[i, f, 1] = x0, x1


def solve_chain(
    diag: np.ndarray, upper: np.ndarray, lower: np.ndarray, rhs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Solve sum of lower[i-1] x[i-1] + diag[i] x[i] + upper[i] x[i+1] = rhs[i] for every frequency.

    diag (n, nf, 2, 2); upper, lower (n-1, nf, 2, 2): row i / column i+1 and row i+1 / column i;
    rhs (n, nf, 2). Returns x (n, nf, 2) and singular (nf,) bool. The blocks are dynamic
    stiffnesses of a passive structure (-i K accretive): with damping every pivot, a Schur
    complement, is invertible; without, a zero pivot marks that frequency singular (x NaN there).
    """
    out = np.empty(rhs.shape, dtype=np.complex128)
    bad = np.zeros(rhs.shape[1], dtype=np.bool_)
    _thomas(
        np.ascontiguousarray(diag, dtype=np.complex128),
        np.ascontiguousarray(upper, dtype=np.complex128),
        np.ascontiguousarray(lower, dtype=np.complex128),
        np.ascontiguousarray(rhs, dtype=np.complex128),
        out,
        bad,
    )
    out[:, bad] = np.nan
    return out, bad


def batched_solve(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.linalg.solve over a leading frequency axis that survives singular frequencies.

    a (nf, n, n), b (nf, n, k). Returns x (nf, n, k), NaN where a[f] is singular, and that mask.
    """
    try:
        x = np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        x = np.full(
            np.broadcast_shapes(a.shape[:-1], b.shape[:-2] + (a.shape[-1],)) + b.shape[-1:],
            np.nan,
            dtype=np.result_type(a, b),
        )
        for f in range(a.shape[0]):
            try:
                x[f] = np.linalg.solve(a[f], b[f])
            except np.linalg.LinAlgError:
                pass
    bad = ~np.all(np.isfinite(x), axis=tuple(range(1, x.ndim)))
    return x, bad


@numba.njit(cache=True, nogil=True)
def _energy(dofs, segs, q, out):  # pragma: no cover - compiled
    nf = dofs.shape[1]
    d = np.empty(4, dtype=np.complex128)
    for f in range(nf):
        acc = 0.0
        for s in segs:
            d[0], d[1], d[2], d[3] = (
                dofs[s, f, 0],
                dofs[s, f, 1],
                dofs[s + 1, f, 0],
                dofs[s + 1, f, 1],
            )
            for i in range(4):
                qd = q[f, i, 0] * d[0] + q[f, i, 1] * d[1] + q[f, i, 2] * d[2] + q[f, i, 3] * d[3]
                acc += (d[i].conjugate() * qd).real
        out[f] += acc


def add_quadratic_forms(dofs: np.ndarray, segs: np.ndarray, q: np.ndarray, out: np.ndarray) -> None:
    """out[f] += sum over segments s of d^H q[f] d, d = [dofs[s, f], dofs[s + 1, f]] (u, phi pairs).

    dofs (nnodes, nf, 2) complex, segs (ns,) int (left node of each segment), q (nf, 4, 4),
    out (nf,).
    """
    _energy(
        np.ascontiguousarray(dofs, dtype=np.complex128),
        np.ascontiguousarray(segs, dtype=np.int64),
        np.ascontiguousarray(q, dtype=np.complex128),
        out,
    )


@numba.njit(cache=True, nogil=True)
def _condense_ends(k, fvec, kc, x_ib, y, feq, bad):  # pragma: no cover - compiled
    nf, n = k.shape[0], k.shape[1]
    ni = n - 4
    lu = np.empty((ni, ni), dtype=np.complex128)
    rhs = np.empty((ni, 5), dtype=np.complex128)
    piv = np.empty(ni, dtype=np.int64)
    bdof = np.array([0, 1, n - 2, n - 1])
    for f in range(nf):
        for i in range(ni):
            for j in range(ni):
                lu[i, j] = k[f, 2 + i, 2 + j]
            for j in range(4):
                rhs[i, j] = k[f, 2 + i, bdof[j]]
            rhs[i, 4] = fvec[f, 2 + i]
        if not _lu(lu, piv):
            bad[f] = True
        _lu_solve(lu, piv, rhs)
        for i in range(ni):
            for j in range(4):
                x_ib[f, i, j] = rhs[i, j]
                v = rhs[i, j]
                if not (np.isfinite(v.real) and np.isfinite(v.imag)):
                    bad[f] = True
            y[f, i] = rhs[i, 4]
        for a in range(4):
            acc_f = 0j
            for i in range(ni):
                acc_f += k[f, bdof[a], 2 + i] * rhs[i, 4]
            feq[f, a] = -acc_f
            for b in range(4):
                acc = 0j
                for i in range(ni):
                    acc += k[f, bdof[a], 2 + i] * rhs[i, b]
                kc[f, a, b] = k[f, bdof[a], bdof[b]] - acc
        if bad[f]:  # as the LAPACK path: nothing of a singular frequency is finite
            kc[f] = np.nan
            feq[f] = np.nan
            for i in range(ni):
                y[f, i] = np.nan
                for j in range(4):
                    x_ib[f, i, j] = np.nan


def condense_ends(k: np.ndarray, fvec: np.ndarray):
    """Static condensation of a cell onto its end DOFs [0, 1, n-2, n-1], per frequency.

    k (nf, n, n), fvec (nf, n) with n > 4. Returns kc (nf, 4, 4), X (nf, n-4, 4), y (nf, n-4) with
    internal DOFs = y - X d_b, the equivalent end load feq (nf, 4) = -K_bi y, and a mask (nf,) of
    frequencies where the internal block is singular (all NaN there). LU with partial pivoting.
    """
    nf, n = k.shape[0], k.shape[1]
    kc = np.empty((nf, 4, 4), dtype=np.complex128)
    x_ib = np.empty((nf, n - 4, 4), dtype=np.complex128)
    y = np.empty((nf, n - 4), dtype=np.complex128)
    feq = np.empty((nf, 4), dtype=np.complex128)
    bad = np.zeros(nf, dtype=np.bool_)
    _condense_ends(
        np.ascontiguousarray(k, dtype=np.complex128),
        np.ascontiguousarray(fvec, dtype=np.complex128),
        kc,
        x_ib,
        y,
        feq,
        bad,
    )
    return kc, x_ib, y, feq, bad
