"""Production solver: exact Timoshenko segments between attachment points, linear in track length.

The rail is cut at supports that lie outside every absorber's station span (and between absorbers
where no support does). Each cell between two cuts is assembled from exact segment dynamic
stiffnesses, pads and condensed absorbers, then condensed onto its two end nodes; identical cells (the
periodic track) are condensed once per frequency. The cut nodes form a block-tridiagonal chain with
semi-infinite rail at both ends, solved by block Thomas elimination vectorised over frequency. Every
formula agrees with the naive Eq. (22) solve in `core.oracle` to round-off (tested).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, fields

import numpy as np

from core import absorber as absorber_mod
from core import geometry, metrics, timoshenko
from core.params import Support, Track

_KEY = 1e9  # positions are merged on a 1 nm grid


def pad_stiffness(support: Support, omega: np.ndarray) -> np.ndarray:
    """Dynamic stiffness (N/m) of pad + sleeper + ballast seen from the rail, Eq. (10)."""
    kp = support.pad_stiffness * (1 + 1j * support.pad_loss_factor)
    kb = support.ballast_stiffness * (1 + 1j * support.ballast_loss_factor)
    ms_w2 = support.sleeper_mass * np.asarray(omega, dtype=float) ** 2
    return kp * (kb - ms_w2) / (kp - ms_w2 + kb)


@dataclass(frozen=True)
class Response:
    """Track response to a unit force (1 N) at `z_force`; frequency axis first. See docs/contracts.md."""

    frequency_hz: np.ndarray
    z_force: float
    transfer_z: np.ndarray
    point_receptance: np.ndarray
    transfer_receptance: np.ndarray
    decay_rate_5span: np.ndarray
    decay_rate_en15461: np.ndarray
    decay_rate_unreliable: np.ndarray
    energy_rail: np.ndarray
    energy_bottom: np.ndarray
    energy_upper: np.ndarray
    energy_bottom_rigid: np.ndarray
    energy_bottom_bending: np.ndarray
    energy_upper_rigid: np.ndarray
    energy_upper_bending: np.ndarray
    pad_forces: np.ndarray | None = None
    spring_forces: np.ndarray | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array field by name (complex kept complex; None fields left out)."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "z_force":
                out[f.name] = np.asarray([v])
            elif v is not None:
                out[f.name] = np.asarray(v)
        return out

    @classmethod
    def from_arrays(cls, d: dict[str, np.ndarray]) -> Response:
        """Inverse of `arrays()`."""
        kw = {f.name: d.get(f.name) for f in fields(cls)}
        kw["z_force"] = float(np.asarray(d["z_force"]).ravel()[0])
        return cls(**kw)

    @classmethod
    def concatenate(cls, parts: list[Response]) -> Response:
        """Join responses of one variant computed over consecutive frequency blocks."""
        first = parts[0]
        kw = {}
        for f in fields(cls):
            v = getattr(first, f.name)
            if f.name in ("z_force", "transfer_z") or v is None:
                kw[f.name] = v
            else:
                kw[f.name] = np.concatenate([getattr(p, f.name) for p in parts], axis=0)
        return cls(**kw)


@dataclass
class _Node:
    z: float
    pad: bool = False
    stations: list[tuple[int, int]] | None = None  # (absorber h, station j)


class _Layout:
    """Nodes, cuts and cells of a track for one load case (frequency independent)."""

    def __init__(self, track: Track, z_force: float, extra: np.ndarray):
        self.track = track
        nodes: dict[int, _Node] = {}

        def node(z: float) -> _Node:
            k = int(round(z * _KEY))
            if k not in nodes:
                nodes[k] = _Node(k / _KEY)
            return nodes[k]

        self.supports = geometry.support_positions(track)
        for z in self.supports:
            node(z).pad = True
        self.stations = geometry.station_positions(track)  # (Ma, Mp)
        spans = []
        for h, row in enumerate(self.stations):
            for j, z in enumerate(row):
                nd = node(z)
                nd.stations = (nd.stations or []) + [(h, j)]
            spans.append((row.min(), row.max()))
        node(z_force)
        for z in extra:
            node(float(z))
        # cut candidates: supports, and a point in each gap between neighbouring absorbers
        cand = [float(z) for z in self.supports]
        for (_, hi), (lo, _) in zip(spans[:-1], spans[1:], strict=True):
            mid = 0.5 * (hi + lo)
            node(mid)
            cand.append(mid)
        keys = sorted(nodes)
        self.z = np.array([nodes[k].z for k in keys])
        self.nodes = [nodes[k] for k in keys]
        self.index = {k: i for i, k in enumerate(keys)}
        tol = 1e-9
        cuts = {self.index[int(round(z * _KEY))] for z in cand
                if not any(lo + tol < z < hi - tol for lo, hi in spans)}
        cuts |= {0, len(keys) - 1}
        self.cuts = np.array(sorted(cuts))
        self.force_node = self.idx(z_force)
        # group cells by signature: identical cells share one condensation per frequency
        self.groups: dict[tuple, list[int]] = defaultdict(list)
        self.cell_absorbers: list[list[int]] = []
        # each absorber belongs to the one cell that holds all its stations
        cut_z = self.z[self.cuts]
        home = [int(np.searchsorted(cut_z, lo + tol, side="right")) - 1 for lo, _ in spans]
        for c in range(len(self.cuts) - 1):
            a, b = self.cuts[c], self.cuts[c + 1]
            local = range(a, b + 1)
            z0 = self.z[a]
            absorbers = [h for h in range(len(spans)) if home[h] == c]
            slot = {h: s for s, h in enumerate(absorbers)}
            sig = tuple(
                (int(round((self.z[i] - z0) * _KEY)),
                 self.nodes[i].pad and a < i < b,
                 tuple((slot[h], j) for h, j in (self.nodes[i].stations or []) if h in slot),
                 i == self.force_node and a < i < b)
                for i in local)
            self.groups[sig].append(c)
            self.cell_absorbers.append(absorbers)

    def idx(self, z: float) -> int:
        return self.index[int(round(z * _KEY))]


def _block_thomas(diag: np.ndarray, upper: np.ndarray, lower: np.ndarray,
                  rhs: np.ndarray) -> np.ndarray:
    """Solve a block-tridiagonal system with 2x2 blocks.

    diag (nI, nf, 2, 2), upper/lower (nI-1, nf, 2, 2) (row n, column n+1 / row n+1, column n),
    rhs (nI, nf, 2). Returns (nI, nf, 2). The blocks are dynamic stiffnesses of a damped passive
    structure (imaginary part positive definite), so the pivots cannot vanish. The 2x2 algebra is
    written out on contiguous per-frequency arrays: numpy's stacked matmul is slow for 2x2 blocks.
    """
    n = diag.shape[0]
    dg = np.ascontiguousarray(np.moveaxis(diag, 1, -1))  # (nI, 2, 2, nf)
    up = np.ascontiguousarray(np.moveaxis(upper, 1, -1))
    lo = np.ascontiguousarray(np.moveaxis(lower, 1, -1))
    g = np.ascontiguousarray(np.moveaxis(rhs, 1, -1))  # (nI, 2, nf)
    inv = np.empty_like(dg)
    a, b, c, d = dg[0, 0, 0], dg[0, 0, 1], dg[0, 1, 0], dg[0, 1, 1]
    det = a * d - b * c
    inv[0, 0, 0], inv[0, 0, 1], inv[0, 1, 0], inv[0, 1, 1] = d / det, -b / det, -c / det, a / det
    for i in range(1, n):
        l00, l01, l10, l11 = lo[i - 1, 0, 0], lo[i - 1, 0, 1], lo[i - 1, 1, 0], lo[i - 1, 1, 1]
        p = inv[i - 1]
        m00 = l00 * p[0, 0] + l01 * p[1, 0]
        m01 = l00 * p[0, 1] + l01 * p[1, 1]
        m10 = l10 * p[0, 0] + l11 * p[1, 0]
        m11 = l10 * p[0, 1] + l11 * p[1, 1]
        u = up[i - 1]
        a = dg[i, 0, 0] - (m00 * u[0, 0] + m01 * u[1, 0])
        b = dg[i, 0, 1] - (m00 * u[0, 1] + m01 * u[1, 1])
        c = dg[i, 1, 0] - (m10 * u[0, 0] + m11 * u[1, 0])
        d = dg[i, 1, 1] - (m10 * u[0, 1] + m11 * u[1, 1])
        det = a * d - b * c
        inv[i, 0, 0], inv[i, 0, 1], inv[i, 1, 0], inv[i, 1, 1] = d / det, -b / det, -c / det, a / det
        g0, g1 = g[i - 1, 0], g[i - 1, 1]
        g[i, 0] -= m00 * g0 + m01 * g1
        g[i, 1] -= m10 * g0 + m11 * g1
    x = np.empty_like(g)
    r0, r1 = g[-1, 0], g[-1, 1]
    x[-1, 0] = inv[-1, 0, 0] * r0 + inv[-1, 0, 1] * r1
    x[-1, 1] = inv[-1, 1, 0] * r0 + inv[-1, 1, 1] * r1
    for i in range(n - 2, -1, -1):
        u = up[i]
        r0 = g[i, 0] - (u[0, 0] * x[i + 1, 0] + u[0, 1] * x[i + 1, 1])
        r1 = g[i, 1] - (u[1, 0] * x[i + 1, 0] + u[1, 1] * x[i + 1, 1])
        x[i, 0] = inv[i, 0, 0] * r0 + inv[i, 0, 1] * r1
        x[i, 1] = inv[i, 1, 0] * r0 + inv[i, 1, 1] * r1
    return np.moveaxis(x, -1, 1)


def _validate(frequency_hz: np.ndarray, transfer_z: np.ndarray, z_force: float) -> None:
    if frequency_hz.ndim != 1 or frequency_hz.size == 0:
        raise ValueError("frequency_hz must be a non-empty 1-D array")
    if np.any(~np.isfinite(frequency_hz)) or np.any(frequency_hz <= 0):
        raise ValueError("frequency_hz must be positive and finite (Hz)")
    if np.any(~np.isfinite(transfer_z)):
        raise ValueError("transfer_z must be finite (m)")
    if not np.isfinite(z_force):
        raise ValueError(f"z_force must be finite, got {z_force!r}")


def solve(track: Track, frequency_hz, z_force: float = 0.0, transfer_z=(), *,
          forces: bool = False, block: int = 64) -> Response:
    """Response of the track to a unit vertical force at `z_force` (m), per frequency (Hz).

    transfer_z: rail positions (m) for transfer receptances. forces: also return pad and absorber
    spring forces. block: frequencies solved together (bounds memory; results do not depend on it).
    """
    f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    tz = np.atleast_1d(np.asarray(transfer_z, dtype=float))
    _validate(f, tz, z_force)
    d = track.sleeper_spacing
    en_z = z_force + metrics.en15461_points(track, z_force)
    dr5_z = z_force + metrics.DR5_SPANS * d
    layout = _Layout(track, z_force, np.concatenate([tz, en_z, [dr5_z]]))
    parts = [_solve_block(layout, f[i:i + block], tz, en_z, dr5_z, forces)
             for i in range(0, f.size, block)]
    return parts[0] if len(parts) == 1 else Response.concatenate(parts)


def _solve_block(lay: _Layout, f: np.ndarray, tz, en_z, dr5_z, forces: bool) -> Response:
    track = lay.track
    w = 2 * np.pi * f
    nf = w.size
    wv = timoshenko.rail_waves(track.rail, w)
    kd = pad_stiffness(track.support, w)
    ca = absorber_mod.condense(track.absorber, w) if track.absorber is not None else None
    seg_k: dict[int, np.ndarray] = {}

    def seg(length_key: int) -> np.ndarray:
        if length_key not in seg_k:
            seg_k[length_key] = timoshenko.segment_stiffness(wv, length_key / _KEY)
        return seg_k[length_key]

    ncut = len(lay.cuts)
    diag = np.zeros((ncut, nf, 2, 2), dtype=complex)
    upper = np.zeros((ncut - 1, nf, 2, 2), dtype=complex)
    lower = np.zeros((ncut - 1, nf, 2, 2), dtype=complex)
    rhs = np.zeros((ncut, nf, 2), dtype=complex)
    recover = []  # (cells, local node global indices, X, y)
    for sig, cells in lay.groups.items():
        nn = len(sig)
        k = np.zeros((nf, 2 * nn, 2 * nn), dtype=complex)
        for a in range(nn - 1):
            s = slice(2 * a, 2 * a + 4)
            k[:, s, s] += seg(sig[a + 1][0] - sig[a][0])
        fvec = np.zeros((nf, 2 * nn), dtype=complex)
        stations_by_slot: dict[int, dict[int, int]] = defaultdict(dict)
        for a, (_, pad, st, force) in enumerate(sig):
            if pad:
                k[:, 2 * a, 2 * a] += kd
            if force:
                fvec[:, 2 * a] = 1.0
            for slot, j in st:
                stations_by_slot[slot][j] = a
        for slot_map in stations_by_slot.values():
            idx = 2 * np.array([slot_map[j] for j in range(len(slot_map))])
            k[:, idx[:, None], idx[None, :]] += ca.stiffness
        bdof = np.array([0, 1, 2 * nn - 2, 2 * nn - 1])
        idof = np.arange(2, 2 * nn - 2)
        kbb = k[:, bdof[:, None], bdof[None, :]]
        if idof.size:
            kbi = k[:, bdof[:, None], idof[None, :]]
            kib = k[:, idof[:, None], bdof[None, :]]
            kii = k[:, idof[:, None], idof[None, :]]
            sol = np.linalg.solve(kii, np.concatenate([kib, fvec[:, idof, None]], axis=2))
            x_ib, y = sol[..., :4], sol[..., 4]
            kc = kbb - kbi @ x_ib
            feq = -(kbi @ y[..., None])[..., 0]
        else:
            kc, x_ib, y, feq = kbb, None, None, np.zeros((nf, 4), dtype=complex)
        for c in cells:
            diag[c] += kc[:, :2, :2]
            diag[c + 1] += kc[:, 2:, 2:]
            upper[c] = kc[:, :2, 2:]
            lower[c] = kc[:, 2:, :2]
            rhs[c] += feq[:, :2]
            rhs[c + 1] += feq[:, 2:]
        g0 = np.array([lay.cuts[c] for c in cells])
        recover.append((np.array(cells), g0, nn, x_ib, y))
    for n, gi in enumerate(lay.cuts):
        if lay.nodes[gi].pad:
            diag[n, :, 0, 0] += kd
        if gi == lay.force_node:
            rhs[n, :, 0] += 1.0
    diag[0] += timoshenko.semi_infinite_stiffness(wv, "left")
    diag[-1] += timoshenko.semi_infinite_stiffness(wv, "right")
    xb = _block_thomas(diag, upper, lower, rhs)  # (ncut, nf, 2)

    dofs = np.empty((lay.z.size, nf, 2), dtype=complex)
    dofs[lay.cuts] = xb
    for cells, g0, nn, x_ib, y in recover:
        if x_ib is None:
            continue
        db = np.concatenate([xb[cells], xb[cells + 1]], axis=-1)  # (nc, nf, 4)
        di = y[None] - np.einsum("fik,cfk->cfi", x_ib, db)  # (nc, nf, ni)
        di = di.reshape(len(cells), nf, nn - 2, 2)
        for a in range(nn - 2):
            dofs[g0 + 1 + a] = di[:, :, a]
    u = dofs[..., 0].T  # (nf, nnodes)

    u0 = u[:, lay.force_node]
    ut = u[:, [lay.idx(z) for z in tz]] if tz.size else np.zeros((nf, 0), dtype=complex)
    u_en = u[:, [lay.idx(z) for z in en_z]]
    u5 = u[:, lay.idx(dr5_z)]
    dr5 = metrics.decay_rate_5span(u0, u5, track.sleeper_spacing)
    dr_en = metrics.decay_rate_en15461(u_en, en_z - en_z[0])
    unreliable = metrics.decay_rate_unreliable(u_en, en_z - en_z[0], dr_en, dr5)

    energy_rail = _rail_energy(lay, wv, dofs, w)
    if ca is not None:
        st_idx = np.array([[lay.idx(z) for z in row] for row in lay.stations])
        br = absorber_mod.bar_response(ca, u[:, st_idx])
        e, er, eb = br.energy, br.energy_rigid, br.energy_bending
        spring = br.forces if forces else None
    else:
        e = er = eb = np.zeros((2, nf))
        spring = None
    pad_f = kd[:, None] * u[:, [lay.idx(z) for z in lay.supports]] if forces else None
    return Response(
        frequency_hz=f, z_force=float(lay.z[lay.force_node]), transfer_z=tz,
        point_receptance=u0, transfer_receptance=ut, decay_rate_5span=dr5,
        decay_rate_en15461=dr_en, decay_rate_unreliable=unreliable, energy_rail=energy_rail,
        energy_bottom=e[0], energy_upper=e[1], energy_bottom_rigid=er[0],
        energy_bottom_bending=eb[0], energy_upper_rigid=er[1], energy_upper_bending=eb[1],
        pad_forces=pad_f, spring_forces=spring)


def _rail_energy(lay: _Layout, wv, dofs: np.ndarray, w: np.ndarray) -> np.ndarray:
    """omega^2 * integral of |u|^2 over the supported length (exact within each segment)."""
    half = lay.track.supported_half_length
    zk = np.round(lay.z * _KEY).astype(np.int64)
    inside = (lay.z[:-1] >= -half - 1e-9) & (lay.z[1:] <= half + 1e-9)
    lengths = np.diff(zk)
    total = np.zeros(w.size)
    u_phi = np.swapaxes(dofs, 0, 1)  # (nf, nnodes, 2)
    for lk in np.unique(lengths[inside]):
        segs = np.nonzero(inside & (lengths == lk))[0]
        q = timoshenko.segment_energy_form(wv, lk / _KEY)  # (nf, 4, 4) Hermitian
        ends = np.concatenate([u_phi[:, segs], u_phi[:, segs + 1]], axis=-1)  # (nf, ns, 4)
        total += np.real(np.sum((ends @ np.swapaxes(q, 1, 2)) * np.conj(ends), axis=(1, 2)))
    return w**2 * total
