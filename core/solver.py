"""Production solver: exact Timoshenko segments between attachment points, linear in track length.

The rail is cut at supports that lie outside every absorber's station span (and between absorbers
where no support does). Each cell between two cuts is assembled from exact segment dynamic
stiffnesses, pads and condensed absorbers, then condensed onto its two end nodes; identical cells
(the periodic track) are condensed once per frequency. The cut nodes form a block-tridiagonal chain
with semi-infinite rail at both ends, solved by block Thomas elimination (`core.kernels`). Every
formula agrees with the naive Eq. (22) solve in `core.oracle` to round-off (tested).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Any

import numpy as np

from core import absorber as absorber_mod
from core import geometry, kernels, metrics, timoshenko
from core.blocking import BLOCK, BLOCK_NODE_FREQUENCIES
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
    """Track response to a unit force (1 N) at `z_force`; frequency axis first (see contracts)."""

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
        kw: dict[str, Any] = {f.name: d.get(f.name) for f in fields(cls)}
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
        cuts = {
            self.index[int(round(z * _KEY))]
            for z in cand
            if not any(lo + tol < z < hi - tol for lo, hi in spans)
        }
        cuts |= {0, len(keys) - 1}
        self.cuts = np.array(sorted(cuts))
        self.force_node = self.idx(z_force)
        # group cells by signature: identical cells share one condensation per frequency
        self.groups: dict[tuple, list[int]] = defaultdict(list)
        self.cell_absorbers: list[list[int]] = []
        # each absorber belongs to the one cell that holds all its stations
        cut_z = self.z[self.cuts]
        # (clamped: a one-station absorber on the last node belongs to the last cell)
        last_cell = len(self.cuts) - 2
        home = [
            min(int(np.searchsorted(cut_z, lo + tol, side="right")) - 1, last_cell)
            for lo, _ in spans
        ]
        for c in range(len(self.cuts) - 1):
            a, b = self.cuts[c], self.cuts[c + 1]
            local = range(a, b + 1)
            z0 = self.z[a]
            absorbers = [h for h in range(len(spans)) if home[h] == c]
            slot = {h: s for s, h in enumerate(absorbers)}
            sig = tuple(
                (
                    int(round((self.z[i] - z0) * _KEY)),
                    self.nodes[i].pad and a < i < b,
                    tuple((slot[h], j) for h, j in (self.nodes[i].stations or []) if h in slot),
                    i == self.force_node and a < i < b,
                )
                for i in local
            )
            self.groups[sig].append(c)
            self.cell_absorbers.append(absorbers)

        # memory per frequency: the node DOFs, or the dense matrix of the largest cell (long bars)
        self.work_per_frequency = max(self.z.size, max(4 * len(s) ** 2 for s in self.groups))
        # frequency-independent index arrays used by every frequency block
        self.cut_pads = np.array([self.nodes[gi].pad for gi in self.cuts])
        self.station_idx = np.array(
            [[self.idx(z) for z in row] for row in self.stations], dtype=int
        ).reshape(self.stations.shape)
        self.support_idx = np.array([self.idx(z) for z in self.supports])
        half = track.supported_half_length
        inside = (self.z[:-1] >= -half - 1e-9) & (self.z[1:] <= half + 1e-9)
        lengths = np.diff(np.array(keys, dtype=np.int64))
        self.segments_by_length = {
            int(lk): np.nonzero(inside & (lengths == lk))[0] for lk in np.unique(lengths[inside])
        }

    def idx(self, z: float) -> int:
        return self.index[int(round(z * _KEY))]

    def indices(self, zs) -> np.ndarray:
        return np.array([self.idx(float(z)) for z in zs], dtype=int)


@lru_cache(maxsize=32)
def _layout(track: Track, z_force: float, extra: tuple[float, ...]) -> _Layout:
    """Layouts are frequency independent: a worker solving many chunks of one variant builds one."""
    return _Layout(track, z_force, np.asarray(extra))


def _validate(
    track: Track, frequency_hz: np.ndarray, transfer_z: np.ndarray, z_force: float, block: int
) -> None:
    if frequency_hz.ndim != 1 or frequency_hz.size == 0:
        raise ValueError("frequency_hz must be a non-empty 1-D array")
    if np.any(~np.isfinite(frequency_hz)) or np.any(frequency_hz <= 0):
        raise ValueError("frequency_hz must be positive and finite (Hz)")
    if np.any(~np.isfinite(transfer_z)):
        raise ValueError("transfer_z must be finite (m)")
    if not np.isfinite(z_force):
        raise ValueError(f"z_force must be finite, got {z_force!r}")
    check_load_position(track, z_force)
    if not isinstance(block, int | np.integer) or block < 1:
        raise ValueError(f"block must be a positive integer, got {block!r}")


def check_load_position(track: Track, z_force: float) -> None:
    """Raise ValueError unless the EN 15461 decay rate has points on the supported track.

    The load must lie on the supported track with at least the first EN 15461 point (a quarter bay
    further out) on it too.
    """
    half = track.supported_half_length
    if abs(z_force) > half + 1e-9 or metrics.en15461_points(track, z_force).size < 2:
        raise ValueError(
            f"z_force = {z_force} m: the load must lie on the supported track, at least a quarter "
            f"bay inside its end (|z| <= {half - 0.25 * track.sleeper_spacing:.6g} m for "
            f"{track.sleepers_each_side} sleepers each side)"
        )


def solve(
    track: Track,
    frequency_hz,
    z_force: float = 0.0,
    transfer_z=(),
    *,
    forces: bool = False,
    block: int = BLOCK,
) -> Response:
    """Response of the track to a unit vertical force at `z_force` (m), per frequency (Hz).

    transfer_z: rail positions (m) for transfer receptances. forces: also return pad and absorber
    spring forces. Accurate from 0.1 Hz (the schemas' lower bound) up; far below that the bar
    energies lose digits to cancellation between the bars' rigid and elastic load parts.
    block: frequencies solved together (bounds memory; results agree to round-off).
    """
    f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    tz = np.atleast_1d(np.asarray(transfer_z, dtype=float))
    _validate(track, f, tz, z_force, block)
    d = track.sleeper_spacing
    en_z = z_force + metrics.en15461_points(track, z_force)
    dr5_z = z_force + metrics.DR5_SPANS * d
    layout = _layout(track, float(z_force), tuple(np.concatenate([tz, en_z, [dr5_z]]).tolist()))
    if block == BLOCK:
        while block > 16 and block * layout.work_per_frequency > BLOCK_NODE_FREQUENCIES:
            block //= 2
    parts = [
        _solve_block(layout, f[i : i + block], tz, en_z, dr5_z, forces)
        for i in range(0, f.size, block)
    ]
    return parts[0] if len(parts) == 1 else Response.concatenate(parts)


def _condense_cell(sig: tuple, nf: int, seg, kd: np.ndarray, ca):
    """Assemble one cell (segments, internal pads, its absorbers, internal load) and condense it.

    Returns kc (nf, 4, 4) on the end DOFs [u, phi left; u, phi right], X (nf, ni, 4) and y (nf, ni)
    with internal DOFs = y - X d_b (None for a cell without internal nodes), and the equivalent end
    load feq (nf, 4).
    """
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
    if not idof.size:
        return kbb, None, None, np.zeros((nf, 4), dtype=complex)
    kbi = k[:, bdof[:, None], idof[None, :]]
    kib = k[:, idof[:, None], bdof[None, :]]
    kii = k[:, idof[:, None], idof[None, :]]
    sol = np.linalg.solve(kii, np.concatenate([kib, fvec[:, idof, None]], axis=2))
    x_ib, y = sol[..., :4], sol[..., 4]
    return kbb - kbi @ x_ib, x_ib, y, -(kbi @ y[..., None])[..., 0]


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
    recover = []  # (cells, first global node of each cell, nodes per cell, X, y)
    for sig, cells_list in lay.groups.items():
        cells = np.array(cells_list)
        kc, x_ib, y, feq = _condense_cell(sig, nf, seg, kd, ca)
        diag[cells] += kc[None, :, :2, :2]
        diag[cells + 1] += kc[None, :, 2:, 2:]
        upper[cells] = kc[None, :, :2, 2:]
        lower[cells] = kc[None, :, 2:, :2]
        rhs[cells] += feq[None, :, :2]
        rhs[cells + 1] += feq[None, :, 2:]
        recover.append((cells, lay.cuts[cells], len(sig), x_ib, y))
    diag[lay.cut_pads, :, 0, 0] += kd
    rhs[lay.cuts == lay.force_node, :, 0] += 1.0
    diag[0] += timoshenko.semi_infinite_stiffness(wv, "left")
    diag[-1] += timoshenko.semi_infinite_stiffness(wv, "right")
    xb = kernels.solve_chain(diag, upper, lower, rhs)  # (ncut, nf, 2)

    dofs = np.empty((lay.z.size, nf, 2), dtype=complex)
    dofs[lay.cuts] = xb
    for cells, g0, nn, x_ib, y in recover:
        if x_ib is None:
            continue
        db = np.concatenate([xb[cells], xb[cells + 1]], axis=-1)  # (nc, nf, 4)
        di = y[None] - (x_ib[None] @ db[..., None])[..., 0]  # (nc, nf, ni)
        di = di.reshape(len(cells), nf, nn - 2, 2)
        for a in range(nn - 2):
            dofs[g0 + 1 + a] = di[:, :, a]

    def u_at(idx) -> np.ndarray:  # rail displacement (nf, ...) at global node indices
        return np.moveaxis(dofs[idx, :, 0], -1, 0) if np.ndim(idx) else dofs[idx, :, 0]

    u0 = u_at(lay.force_node)
    ut = u_at(lay.indices(tz))
    u_en = u_at(lay.indices(en_z))
    dr5 = metrics.decay_rate_5span(u0, u_at(lay.idx(dr5_z)), track.sleeper_spacing)
    dr_en = metrics.decay_rate_en15461(u_en, en_z - en_z[0])
    unreliable = metrics.decay_rate_unreliable(u_en, en_z - en_z[0], dr_en, dr5)
    if dr5_z > track.supported_half_length + 1e-9:  # DR5's far point is off the supports
        unreliable = np.ones_like(unreliable)

    energy_rail = np.zeros(nf)
    for lk, segs in lay.segments_by_length.items():
        kernels.add_quadratic_forms(
            dofs, segs, timoshenko.segment_energy_form(wv, lk / _KEY), energy_rail
        )
    energy_rail *= w**2
    if ca is not None:
        br = absorber_mod.bar_response(ca, u_at(lay.station_idx))
        e, er, eb = br.energy, br.energy_rigid, br.energy_bending
        spring = br.forces if forces else None
    else:
        e = er = eb = np.zeros((2, nf))
        spring = None
    pad_f = kd[:, None] * u_at(lay.support_idx) if forces else None
    return Response(
        frequency_hz=f,
        z_force=float(lay.z[lay.force_node]),
        transfer_z=tz,
        point_receptance=u0,
        transfer_receptance=ut,
        decay_rate_5span=dr5,
        decay_rate_en15461=dr_en,
        decay_rate_unreliable=unreliable,
        energy_rail=energy_rail,
        energy_bottom=e[0],
        energy_upper=e[1],
        energy_bottom_rigid=er[0],
        energy_bottom_bending=eb[0],
        energy_upper_rigid=er[1],
        energy_upper_bending=eb[1],
        pad_forces=pad_f,
        spring_forces=spring,
    )


@dataclass(frozen=True)
class AbsorberField:
    """Displacement (m/N) along both bars of one absorber, split as in the paper's Fig. 6.

    z (nz,): local coordinate along the bar, m; centre: the absorber's centre on the rail, m;
    bottom, upper (nf, nz) complex: total displacement; *_rigid: its rigid-body part (modes 1-2);
    *_bending: the rest.
    """

    frequency_hz: np.ndarray
    centre: float
    z: np.ndarray
    bottom: np.ndarray
    upper: np.ndarray
    bottom_rigid: np.ndarray
    upper_rigid: np.ndarray

    @property
    def bottom_bending(self) -> np.ndarray:
        return self.bottom - self.bottom_rigid

    @property
    def upper_bending(self) -> np.ndarray:
        return self.upper - self.upper_rigid


def absorber_field(
    track: Track, frequency_hz, z_force: float = 0.0, absorber: int | None = None, nz: int = 49
) -> AbsorberField:
    """Bars' displacement along one absorber (default: the one nearest the load), per frequency."""
    from core import bars

    ab = track.absorber
    if ab is None:
        raise ValueError("track.absorber is None: there is no absorber to evaluate")
    centres = geometry.absorber_centres(track)
    h = int(np.argmin(np.abs(centres - z_force))) if absorber is None else int(absorber)
    if not 0 <= h < centres.size:
        raise ValueError(f"absorber index {absorber} out of range 0..{centres.size - 1}")
    f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    stations = geometry.station_positions(track)[h]
    u_rail = solve(track, f, z_force, stations).transfer_receptance  # (nf, Mp)
    ca = absorber_mod.condense(ab, 2 * np.pi * f)
    loads = [p[:, 0] for p in absorber_mod.station_response(ca, u_rail[:, None])[-1]]
    z = np.linspace(0, ab.length, nz)
    xs = np.asarray(ab.station_positions())
    w2 = (2 * np.pi * f) ** 2
    out = []
    for bar, p in zip((ab.bottom, ab.upper), loads, strict=True):
        beta = bars.receptance(bar, ab.length, 2 * np.pi * f, z, xs, ab.model)
        total = (beta @ p[..., None])[..., 0]
        shapes = bars.mode_shapes(bar, ab.length, 2, np.concatenate([z, xs]))
        q = -(p @ shapes[:, nz:].T) / w2[:, None]  # rigid modal coordinates
        out.append((total, q @ shapes[:, :nz]))
    return AbsorberField(
        frequency_hz=f,
        centre=float(centres[h]),
        z=z,
        bottom=out[0][0],
        upper=out[1][0],
        bottom_rigid=out[0][1],
        upper_rigid=out[1][1],
    )
