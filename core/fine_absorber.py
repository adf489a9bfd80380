"""The fine-station absorber: bar DOFs kept beside the rail's, so a cell stays banded.

An absorber with many stations (500 at 1 mm) couples every station to every other through its
bars; condensing the bars first (`core.absorber.condense`) makes an Mp x Mp dense rail stiffness
and two O(Mp^3) factorisations per frequency. Here each bar is instead a chain of exact
Euler-Bernoulli pieces between its stations (`core.fine_bars`), with the two free overhangs
condensed onto the first and last station, and its DOFs [u, u'] at each station stay unknowns:
ordered along the rail, the cell's matrix is banded (6 DOFs a station node) and is eliminated
station by station (`core.fine_kernels`), O(Mp) per frequency. The rigid bar model (two modal
coordinates per bar, coupling every station) is a banded system with a dense border of 4 DOFs
an absorber, still O(Mp).

Given the rail displacement at the stations, the bars follow from the bars' own banded system;
their |v|^2 integrals by Gauss quadrature of the exact piece shapes, the rigid-body part from
the modal coordinates q_n = int rho A W_n u dz of the two mass-normalised rigid modes, and the
bending part as the field less its rigid part, integrated directly. Same model, same outputs as
`core.absorber` (`BarResponse`), exactly (tested against it and against `core.oracle`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from core import bars, fine_bars, fine_kernels
from core.params import Absorber

# absorbers with more stations than this take the banded path (`core.absorber.condense`)
MIN_FINE_STATIONS = 32
_CHUNK = 4_000_000  # complex values per temporary when evaluating bar fields


@dataclass(frozen=True)
class BarPieces:
    """One bar of a fine absorber at a block of frequencies.

    COO entries (rows, cols, vals (nf, ne)) of its dynamic stiffness on its DOFs (beam: u, u' at
    each station, 2 Mp; rigid: the two modal coordinates); at_station (nf or 1, Mp, ndof): its
    displacement at each station; quadrature points z_q (nq,), weights w_q, and the field at them
    as shape (nf, nq, 4) times DOFs dofs (nq, 4) (beam only).
    """

    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray
    quad_z: np.ndarray
    quad_w: np.ndarray
    shape: np.ndarray
    dofs: np.ndarray
    rigid: np.ndarray  # (2, nq) mass-normalised rigid modes at quad_z


@dataclass(frozen=True)
class FineAbsorber:
    """Per-frequency data of a fine absorber (in place of `core.absorber.CondensedAbsorber`).

    Absorber DOFs: beam: station j holds [u1, u1', u2, u2'] at 4j..4j+3 (bottom, upper bar);
    rigid: [q1_1, q1_2, q2_1, q2_2], the bars' rigid modal coordinates (kg^1/2 m).
    rows, cols, vals: COO of the bars and the K2 springs on those DOFs (the absorber alone, the
    rail held fixed); coupling to the rail u at station j: K[dof, u_j] = c_val for entries
    (c_dof, c_station); rail_diag = K1 + K3 on each station's rail u.
    """

    omega: np.ndarray
    absorber: Absorber
    stations: np.ndarray
    k1: complex
    k2: complex
    k3: complex
    n_dof: int
    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray
    c_dof: np.ndarray
    c_station: np.ndarray
    c_val: np.ndarray
    rail_diag: complex
    bars: tuple[BarPieces, BarPieces]
    at_station: np.ndarray  # rigid (2, Mp, 4): bar displacement at station j from the DOFs
    mass_per_length: tuple[float, float]

    @property
    def rigid_model(self) -> bool:
        return self.absorber.model == "rigid"


def is_fine(ca: object) -> bool:
    """True for the banded representation of an absorber."""
    return isinstance(ca, FineAbsorber)


def _beam_bar(bar, length: float, xs: np.ndarray, w: np.ndarray, b: int) -> BarPieces:
    """Pieces of one bending bar; its DOFs u, u' at station j are 4j + 2b, 4j + 2b + 1."""
    mp = xs.size
    k_max = float(np.abs(fine_bars.wavenumber(bar, np.array([w.max()])))[0])
    rows, cols, vals, zq, wq, shapes, dofs = [], [], [], [], [], [], []
    nf = w.size
    gaps = np.diff(xs)
    lengths = np.round(gaps, 12)
    for lk in np.unique(lengths):
        idx = np.nonzero(lengths == lk)[0]
        xq, wl = fine_bars.gauss(fine_bars.gauss_points(k_max, lk), lk)
        kseg, nseg = fine_bars.segment(bar, w, float(lk), xq)
        d4 = np.stack(
            [4 * idx + 2 * b, 4 * idx + 2 * b + 1, 4 * idx + 4 + 2 * b, 4 * idx + 5 + 2 * b], 1
        )
        rows.append(np.repeat(d4, 4, axis=1).ravel())
        cols.append(np.tile(d4, (1, 4)).ravel())
        vals.append(np.broadcast_to(kseg.reshape(nf, 1, 16), (nf, idx.size, 16)).reshape(nf, -1))
        zq.append((xs[idx, None] + xq[None]).ravel())
        wq.append(np.tile(wl, idx.size))
        shapes.append(
            np.broadcast_to(nseg[:, None], (nf, idx.size) + nseg.shape[1:]).reshape(nf, -1, 4)
        )
        dofs.append(np.repeat(d4, xq.size, axis=0))
    for station_left, j, a in ((False, 0, xs[0]), (True, mp - 1, length - xs[-1])):
        if a <= 1e-12 * length:
            continue
        xq, wl = fine_bars.gauss(fine_bars.gauss_points(k_max, a), a)
        koh, noh = fine_bars.overhang(bar, w, float(a), station_left, xq)
        d2 = np.array([4 * j + 2 * b, 4 * j + 2 * b + 1])
        rows.append(np.repeat(d2, 2))
        cols.append(np.tile(d2, 2))
        vals.append(koh.reshape(nf, 4))
        zq.append(xq if not station_left else xs[-1] + xq)
        wq.append(wl)
        sh = np.zeros((nf, xq.size, 4), dtype=complex)
        sh[..., :2] = noh
        shapes.append(sh)
        dofs.append(np.broadcast_to(np.concatenate([d2, d2]), (xq.size, 4)))
    z_all = np.concatenate(zq)
    return BarPieces(
        rows=np.concatenate(rows),
        cols=np.concatenate(cols),
        vals=np.concatenate(vals, axis=1),
        quad_z=z_all,
        quad_w=np.concatenate(wq),
        shape=np.concatenate(shapes, axis=1),
        dofs=np.concatenate(dofs, axis=0),
        rigid=bars.mode_shapes(bar, length, 2, z_all),
    )


def condense(absorber: Absorber, omega: np.ndarray) -> FineAbsorber:
    """The absorber's banded pieces at angular frequencies `omega` (rad/s)."""
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    nf = w.size
    xs = np.asarray(absorber.station_positions())
    mp = xs.size
    length = absorber.length
    c = 1 + 1j * absorber.loss_factor
    k1, k2, k3 = absorber.k1 * c, absorber.k2 * c, absorber.k3_value * c
    pair = (absorber.bottom, absorber.upper)
    j = np.arange(mp)
    if absorber.model == "rigid":
        n_dof = 4
        shapes = np.stack([bars.mode_shapes(b, length, 2, xs) for b in pair])  # (2, 2, Mp)
        at = np.zeros((2, mp, 4))
        at[0, :, :2], at[1, :, 2:] = shapes[0].T, shapes[1].T
        # absorber alone: -w^2 I on the modal coordinates, springs K1 + K2, K2 + K3, -K2 across
        g = np.einsum("bmj,cnj->bcmn", shapes, shapes)  # sum_j W_m(z_j) W_n(z_j), bars b, c
        blocks = np.zeros((nf, 4, 4), dtype=complex)
        blocks[:, :2, :2] = (k1 + k2) * g[0, 0]
        blocks[:, 2:, 2:] = (k2 + k3) * g[1, 1]
        blocks[:, :2, 2:] = -k2 * g[0, 1]
        blocks[:, 2:, :2] = -k2 * g[1, 0]
        blocks -= w[:, None, None] ** 2 * np.eye(4)
        rows, cols = np.repeat(np.arange(4), 4), np.tile(np.arange(4), 4)
        vals = blocks.reshape(nf, 16)
        c_dof = np.repeat(np.arange(4), mp)
        c_station = np.tile(j, 4)
        c_val = np.concatenate(
            [-k1 * shapes[0, m] for m in range(2)] + [-k3 * shapes[1, m] for m in range(2)]
        )
        bar_pieces = tuple(
            BarPieces(
                rows=np.zeros(0, int),
                cols=np.zeros(0, int),
                vals=np.zeros((nf, 0), complex),
                quad_z=np.zeros(0),
                quad_w=np.zeros(0),
                shape=np.zeros((nf, 0, 4), complex),
                dofs=np.zeros((0, 4), int),
                rigid=np.zeros((2, 0)),
            )
            for _ in pair
        )
    else:
        n_dof = 4 * mp
        at = np.zeros((2, 0, n_dof))  # unused: the stations' u are DOFs
        bar_pieces = tuple(_beam_bar(bar, length, xs, w, b) for b, bar in enumerate(pair))
        u1, u2 = 4 * j, 4 * j + 2
        springs_r = np.concatenate([u1, u2, u1, u2])
        springs_c = np.concatenate([u1, u2, u2, u1])
        springs_v = np.concatenate(
            [np.full(mp, k1 + k2), np.full(mp, k2 + k3), np.full(2 * mp, -k2)]
        )
        rows = np.concatenate([bar_pieces[0].rows, bar_pieces[1].rows, springs_r])
        cols = np.concatenate([bar_pieces[0].cols, bar_pieces[1].cols, springs_c])
        vals = np.concatenate(
            [
                bar_pieces[0].vals,
                bar_pieces[1].vals,
                np.broadcast_to(springs_v, (nf, springs_v.size)),
            ],
            axis=1,
        )
        c_dof = np.concatenate([u1, u2])
        c_station = np.concatenate([j, j])
        c_val = np.concatenate([np.full(mp, -k1), np.full(mp, -k3)])
    return FineAbsorber(
        omega=w,
        absorber=absorber,
        stations=xs,
        k1=k1,
        k2=k2,
        k3=k3,
        n_dof=n_dof,
        rows=rows,
        cols=cols,
        vals=vals,
        c_dof=c_dof,
        c_station=c_station,
        c_val=np.asarray(c_val, dtype=complex),
        rail_diag=k1 + k3,
        bars=bar_pieces,  # type: ignore[arg-type]
        at_station=at,
        mass_per_length=(absorber.bottom.mass_per_length, absorber.upper.mass_per_length),
    )


def _bandwidths(
    rows: np.ndarray, cols: np.ndarray, g2i: np.ndarray, n_band: int
) -> tuple[int, int]:
    r, c = g2i[rows], g2i[cols]
    inside = (r >= 0) & (c >= 0) & (r < n_band) & (c < n_band)
    d = c[inside] - r[inside]
    return (int(max(0, -d.min())), int(max(0, d.max()))) if d.size else (0, 0)


def bar_dofs(fa: FineAbsorber, u_rail: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Absorber DOFs (nf, n_dof, k) for rail displacements u_rail (nf, Mp, k) at the stations.

    Solves the absorber alone with the rail displacement imposed through K1 and K3; the mask
    (nf,) marks frequencies where that system is singular (NaN there).
    """
    nf, mp, k = u_rail.shape
    n = fa.n_dof
    rigid = fa.rigid_model
    g2i = np.arange(n)
    n_band = 0 if rigid else n
    kl, ku = _bandwidths(fa.rows, fa.cols, g2i, n_band)
    ab, cb, db, eb, rhs, _, _ = fine_kernels.assemble(
        fa.rows, fa.cols, fa.vals, g2i, n_band, n - n_band, kl, ku, k, 0
    )
    # rhs = -K[dof, u] u: the coupling entries are -K1, -K3 (times the rigid shapes)
    np.add.at(rhs, (slice(None), fa.c_dof), -fa.c_val[None, :, None] * u_rail[:, fa.c_station])
    return fine_kernels.solve_bordered(ab, cb, db, eb, rhs, kl, ku)


def station_response(fa: FineAbsorber, u_rail: np.ndarray):
    """As `core.absorber.station_response`: u1, u2, f1, f2, f3 and the net bar loads, each
    (nf, Ma, Mp), for rail displacements u_rail (nf, Ma, Mp) at the stations."""
    d, _ = bar_dofs(fa, np.swapaxes(u_rail, 1, 2))  # (nf, n_dof, Ma)
    return _from_dofs(fa, u_rail, d)


def _from_dofs(fa: FineAbsorber, u_rail: np.ndarray, d: np.ndarray):
    if fa.rigid_model:  # bar displacement at the stations from the modal coordinates
        u1 = np.swapaxes(fa.at_station[0] @ d, 1, 2)  # (nf, Ma, Mp)
        u2 = np.swapaxes(fa.at_station[1] @ d, 1, 2)
    else:  # the stations' u DOFs themselves
        j = 4 * np.arange(fa.stations.size)
        u1, u2 = np.swapaxes(d[:, j], 1, 2), np.swapaxes(d[:, j + 2], 1, 2)
    f1 = fa.k1 * (u_rail - u1)
    f2 = fa.k2 * (u2 - u1)
    f3 = fa.k3 * (u_rail - u2)
    return u1, u2, f1, f2, f3, (f1 + f2, f3 - f2)


def _bar_energies(fa: FineAbsorber, b: int, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """|v|^2 integrals along bar b (whole, rigid, bending), each (nf, k), for DOFs d (nf, n, k)."""
    w2 = fa.omega**2
    rho_a = fa.mass_per_length[b]
    if fa.rigid_model:
        q = d[:, 2 * b : 2 * b + 2]  # mass-normalised modal coordinates
        e = w2[:, None] * np.sum(np.abs(q) ** 2, axis=1) / rho_a
        return e, e, np.zeros_like(e)
    bp = fa.bars[b]
    nf, _, k = d.shape
    total = np.zeros((nf, k))
    bend = np.zeros((nf, k))
    q = np.zeros((nf, 2, k), dtype=complex)
    step = max(1, _CHUNK // max(1, nf * bp.quad_z.size))
    fields = []
    for a0 in range(0, k, step):
        dd = d[:, :, a0 : a0 + step]  # (nf, n, kk)
        # u at the quadrature points: sum over the piece's 4 DOFs of shape x DOF
        u = np.einsum("fqi,fqik->fqk", bp.shape, dd[:, bp.dofs])
        q[:, :, a0 : a0 + step] = rho_a * np.einsum("nq,q,fqk->fnk", bp.rigid, bp.quad_w, u)
        total[:, a0 : a0 + step] = np.einsum("q,fqk->fk", bp.quad_w, np.abs(u) ** 2)
        fields.append((a0, u))
    for a0, u in fields:
        bent = u - np.einsum("nq,fnk->fqk", bp.rigid, q[:, :, a0 : a0 + u.shape[2]])
        bend[:, a0 : a0 + u.shape[2]] = np.einsum("q,fqk->fk", bp.quad_w, np.abs(bent) ** 2)
    rig = np.sum(np.abs(q) ** 2, axis=1) / rho_a
    return w2[:, None] * total, w2[:, None] * rig, w2[:, None] * bend


def bar_response(fa: FineAbsorber, u_rail: np.ndarray):
    """As `core.absorber.bar_response`, for rail displacements u_rail (nf, Ma, Mp)."""
    from core.absorber import BarResponse

    d, _ = bar_dofs(fa, np.swapaxes(u_rail, 1, 2))
    u1, u2, f1, f2, f3, _ = _from_dofs(fa, u_rail, d)
    parts = [_bar_energies(fa, b, d) for b in range(2)]
    return BarResponse(
        u_bars=np.stack([u1, u2]),
        forces=np.stack([f1, f2, f3], axis=-1),
        energy=np.stack([p[0].sum(axis=1) for p in parts]),
        energy_rigid=np.stack([p[1].sum(axis=1) for p in parts]),
        energy_bending=np.stack([p[2].sum(axis=1) for p in parts]),
    )


def energy_forms(fa: FineAbsorber, b: int, r: np.ndarray) -> np.ndarray:
    """Hermitian forms (3, nf, k, k) of bar b's |v|^2 integrals (whole, rigid, bending) for rail
    displacements r (nf, Mp, k) at the stations: the energy of r c is c^H form c."""
    d, _ = bar_dofs(fa, r)
    w2 = fa.omega**2
    rho_a = fa.mass_per_length[b]
    if fa.rigid_model:
        q = d[:, 2 * b : 2 * b + 2]
        f = np.conj(np.swapaxes(q, 1, 2)) @ q / rho_a * w2[:, None, None]
        return np.stack([f, f, np.zeros_like(f)])
    bp = fa.bars[b]
    u = np.einsum("fqi,fqik->fqk", bp.shape, d[:, bp.dofs])  # (nf, nq, k)
    q = rho_a * np.einsum("nq,q,fqk->fnk", bp.rigid, bp.quad_w, u)
    bent = u - np.einsum("nq,fnk->fqk", bp.rigid, q)
    uw = u * bp.quad_w[None, :, None]
    bw = bent * bp.quad_w[None, :, None]
    out = np.stack(
        [
            np.conj(np.swapaxes(uw, 1, 2)) @ u,
            np.conj(np.swapaxes(q, 1, 2)) @ q / rho_a,
            np.conj(np.swapaxes(bw, 1, 2)) @ bent,
        ]
    )
    return out * w2[None, :, None, None]


# ------------------------------------------------------------------ cells with fine absorbers


@dataclass(frozen=True)
class _CellPattern:
    """Frequency-independent DOF numbering of a cell with fine absorbers."""

    n_total: int
    base: np.ndarray  # (nn,) first DOF (rail u) of each node
    bar_map: np.ndarray  # (n_slots, n_dof) global DOF of each absorber DOF
    station_node: np.ndarray  # (n_slots, Mp)
    g2i: np.ndarray  # global -> internal (>= 0) or -1 - boundary index
    n_band: int
    n_border: int
    rail_internal: np.ndarray  # internal index of rail DOFs of nodes 1..nn-2, node order


@lru_cache(maxsize=64)
def _pattern(sig: tuple, n_dof: int, rigid: bool) -> _CellPattern:
    nn = len(sig)
    slots: dict[int, dict[int, int]] = {}
    count = np.full(nn, 2)
    order: list[list[tuple[int, int]]] = [[] for _ in range(nn)]
    for a, (_, _, st, _) in enumerate(sig):
        for slot, j in st:
            slots.setdefault(slot, {})[j] = a
            order[a].append((slot, j))
            if not rigid:
                count[a] += 4
    base = np.concatenate([[0], np.cumsum(count)[:-1]])
    n_slots = len(slots)
    mp = len(slots[0]) if n_slots else 0
    station_node = np.array([[slots[h][j] for j in range(mp)] for h in range(n_slots)], dtype=int)
    n_rail_bar = int(count.sum())
    bar_map = np.empty((n_slots, n_dof), dtype=int)
    for a in range(nn):
        for i, (slot, j) in enumerate(order[a]):
            if not rigid:
                bar_map[slot, 4 * j : 4 * j + 4] = base[a] + 2 + 4 * i + np.arange(4)
    if rigid:
        bar_map[:] = n_rail_bar + np.arange(n_slots * 4).reshape(n_slots, 4)
    n_total = n_rail_bar + (4 * n_slots if rigid else 0)
    boundary = np.array([0, 1, base[-1], base[-1] + 1])
    g2i = np.empty(n_total, dtype=int)
    internal = np.setdiff1d(np.arange(n_total), boundary)
    g2i[internal] = np.arange(internal.size)
    g2i[boundary] = -1 - np.arange(4)
    n_border = 4 * n_slots if rigid else 0
    rail = np.stack([base[1:-1], base[1:-1] + 1], axis=1).ravel()
    return _CellPattern(
        n_total=n_total,
        base=base,
        bar_map=bar_map,
        station_node=station_node,
        g2i=g2i,
        n_band=internal.size - n_border,
        n_border=n_border,
        rail_internal=g2i[rail],
    )


def condense_cell(sig: tuple, nf: int, seg, kd: np.ndarray, fa: FineAbsorber):
    """As `core.assembly.condense_cell` for a cell holding fine absorbers (same returns).

    The rail DOFs of every node and the absorbers' DOFs are eliminated together by one banded
    solve; only the rail's internal DOFs are returned for recovery (the bars follow from the
    rail at their stations, `bar_response`).
    """
    nn = len(sig)
    pat = _pattern(sig, fa.n_dof, fa.rigid_model)
    base = pat.base
    rows, cols, vals = [], [], []
    # rail pieces between consecutive nodes
    lengths = [sig[a + 1][0] - sig[a][0] for a in range(nn - 1)]
    for lk in sorted(set(lengths)):
        a = np.nonzero(np.array(lengths) == lk)[0]
        d4 = np.stack([base[a], base[a] + 1, base[a + 1], base[a + 1] + 1], axis=1)
        rows.append(np.repeat(d4, 4, axis=1).ravel())
        cols.append(np.tile(d4, (1, 4)).ravel())
        vals.append(np.broadcast_to(seg(lk).reshape(nf, 1, 16), (nf, a.size, 16)).reshape(nf, -1))
    pads = np.array([a for a, node in enumerate(sig) if node[1]], dtype=int)
    if pads.size:
        rows.append(base[pads])
        cols.append(base[pads])
        vals.append(np.broadcast_to(kd[:, None], (nf, pads.size)))
    for h in range(pat.station_node.shape[0]):
        u_j = base[pat.station_node[h]]
        rows += [u_j, pat.bar_map[h][fa.rows], pat.bar_map[h][fa.c_dof], u_j[fa.c_station]]
        cols += [u_j, pat.bar_map[h][fa.cols], u_j[fa.c_station], pat.bar_map[h][fa.c_dof]]
        cv = np.broadcast_to(fa.c_val, (nf, fa.c_val.size))
        vals += [np.full((nf, u_j.size), fa.rail_diag), fa.vals, cv, cv]
    r, c = np.concatenate(rows), np.concatenate(cols)
    v = np.concatenate([np.broadcast_to(x, (nf, x.shape[-1])) for x in vals], axis=1)
    kl, ku = _bandwidths(r, c, pat.g2i, pat.n_band)
    ab, cb, db, eb, rhs, kbi, kbb = fine_kernels.assemble(
        r, c, v, pat.g2i, pat.n_band, pat.n_border, kl, ku, 5, 4
    )
    force = [a for a, node in enumerate(sig) if node[3]]
    for a in force:
        rhs[:, pat.g2i[base[a]], 4] = 1.0
    x, bad = fine_kernels.solve_bordered(ab, cb, db, eb, rhs, kl, ku)
    kc = kbb - kbi @ x[..., :4]
    feq = -(kbi @ x[..., 4:5])[..., 0]
    if np.any(bad):
        kc[bad], feq[bad] = np.nan, np.nan
    if nn == 2:
        return kc, None, None, feq, bad
    xr = x[:, pat.rail_internal]
    return kc, np.ascontiguousarray(xr[..., :4]), np.ascontiguousarray(xr[..., 4]), feq, bad


def has_stations(sig: tuple) -> bool:
    """True when a cell signature holds absorber stations."""
    return any(node[2] for node in sig)
