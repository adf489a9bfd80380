"""The naive dense solve of Eq. (22), exactly as printed: the oracle (tests and benchmarks only).

Unknowns: pad forces F_p (N), and per absorber station F_1 (rail-bottom), F_3 (rail-upper),
F_2 (bottom-upper); one dense system of size N + 3M per frequency built from the receptances alpha
(infinite Timoshenko rail) and beta_1, beta_2 (free-free bars).
"""

from __future__ import annotations

import numpy as np

from core import bars, geometry, timoshenko
from core.params import Track
from core.solver import pad_stiffness


def solve_dense(
    track: Track, frequency_hz, z_force: float = 0.0, z_out=()
) -> dict[str, np.ndarray]:
    """Rail displacement (m/N) at `z_out` and the restoring forces, by Eqs. (18)-(22) and (7).

    Returns {"u": (nf, n_out), "u_bottom", "u_upper": (nf, Ma, Mp) at the stations,
    "pad_forces": (nf, N), "f1", "f2", "f3": (nf, Ma, Mp)}.
    """
    f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    w = 2 * np.pi * f
    zo = np.atleast_1d(np.asarray(z_out, dtype=float))
    zp = geometry.support_positions(track)
    zs = geometry.station_positions(track)  # (Ma, Mp)
    ma, mp = zs.shape if zs.size else (0, 0)
    zm = zs.ravel()
    n, m = zp.size, zm.size
    rail = track.rail
    ab = track.absorber
    out = {"u": np.empty((f.size, zo.size), complex), "pad_forces": np.empty((f.size, n), complex)}
    for key in ("u_bottom", "u_upper", "f1", "f2", "f3"):
        out[key] = np.empty((f.size, ma, mp), complex)
    zall = np.concatenate([zp, zm])
    for i, wi in enumerate(w):
        wv = timoshenko.rail_waves(rail, np.array([wi]))

        def alpha(a: np.ndarray, b: np.ndarray, wv=wv) -> np.ndarray:
            return timoshenko.receptance_from_waves(wv, a[:, None] - b[None, :])[0]

        a_all = alpha(zall, zall)  # rail receptance between every pad/station pair
        kd = pad_stiffness(track.support, wi)
        size = n + 3 * m
        a = np.zeros((size, size), complex)
        b = np.zeros(size, complex)
        p, s1, s3, s2 = (
            slice(0, n),
            slice(n, n + m),
            slice(n + m, n + 2 * m),
            slice(n + 2 * m, size),
        )
        rhs_rail = alpha(zall, np.array([z_force]))[:, 0]
        # Eq. (18): pads
        a[p, p] = a_all[:n, :n] + np.eye(n) / kd
        a[p, s1] = a_all[:n, n:]
        a[p, s3] = a_all[:n, n:]
        b[p] = rhs_rail[:n]
        if m:
            c = 1 + 1j * ab.loss_factor
            k1, k2, k3 = ab.k1 * c, ab.k2 * c, ab.k3_value * c
            xs = np.asarray(ab.station_positions())
            b1 = bars.receptance(ab.bottom, ab.length, np.array([wi]), xs, xs, ab.model)[0]
            b2 = bars.receptance(ab.upper, ab.length, np.array([wi]), xs, xs, ab.model)[0]
            bb1 = np.kron(np.eye(ma), b1)  # block diagonal: each absorber's bars act alone
            bb2 = np.kron(np.eye(ma), b2)
            rail_rows = (a_all[n:, :n], a_all[n:, n:])
            # Eq. (19): K1 springs; bottom bar U1 = beta1 (F1 + F2)
            a[s1, p] = rail_rows[0]
            a[s1, s1] = rail_rows[1] + np.eye(m) / k1 + bb1
            a[s1, s3] = rail_rows[1]
            a[s1, s2] = bb1
            b[s1] = rhs_rail[n:]
            # Eq. (20): K3 springs; upper bar U2 = beta2 (F3 - F2)
            a[s3, p] = rail_rows[0]
            a[s3, s1] = rail_rows[1]
            a[s3, s3] = rail_rows[1] + np.eye(m) / k3 + bb2
            a[s3, s2] = -bb2
            b[s3] = rhs_rail[n:]
            # Eq. (21): K2 springs, F2 = K2 (U2 - U1)
            a[s2, s1] = bb1
            a[s2, s3] = -bb2
            a[s2, s2] = np.eye(m) / k2 + bb1 + bb2
        x = np.linalg.solve(a, b)
        fp, f1, f3, f2 = x[p], x[s1], x[s3], x[s2]
        # Eq. (7): rail displacement at the output points
        out["u"][i] = (
            alpha(zo, np.array([z_force]))[:, 0]
            - alpha(zo, zp) @ fp
            - (alpha(zo, zm) @ (f1 + f3) if m else 0)
        )
        out["pad_forces"][i] = fp
        if m:
            out["f1"][i], out["f2"][i], out["f3"][i] = (v.reshape(ma, mp) for v in (f1, f2, f3))
            out["u_bottom"][i] = (bb1 @ (f1 + f2)).reshape(ma, mp)
            out["u_upper"][i] = (bb2 @ (f3 - f2)).reshape(ma, mp)
    return out
