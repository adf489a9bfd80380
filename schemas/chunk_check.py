"""What a chunk result must hold to fit its task: every array, its dtype, shape and finiteness.

The coordinator checks each result against the task it leased (a result is bus input: anyone on
the bus can publish one), and the worker checks its own solver output with `non_finite` before
publishing, so a solver that yields NaN or infinity fails the chunk with a clear reason instead of
archiving it. The arrays are those of `core.solver.Response.arrays()` (docs/contracts.md).

Two non-finite values are the exact model's own and pass: NaN at a singular frequency (an undamped
resonance hit exactly: core marks it unreliable and every result is NaN there, so the point
receptance and the rail energy are NaN with the flag set), and +infinity in the energies of an
infinite track with a zero loss factor (its waves carry energy to infinity undamped in the pass
bands). Any other NaN or infinity is a defect.

A singular frequency is one the coordinator can bound, not one it takes on a worker's word: with
every loss factor > 0 the dynamic stiffness K(1 + i eta) - omega^2 M of the track has a positive
definite imaginary part, so no real frequency is singular and a result marking one is refused;
with some loss factor 0, an exact hit of an undamped resonance is an isolated event, so at most
MAX_SINGULAR_SHARE of a chunk's frequencies (at least one) may be marked singular.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any

import numpy as np

from core import bands as core_bands
from core import metrics

#: name -> (dtype, "f" if the frequency axis comes first); the arrays every result carries
REQUIRED: dict[str, tuple[str, bool]] = {
    "frequency_hz": ("<f8", True),
    "z_force": ("<f8", False),
    "transfer_z": ("<f8", False),
    "point_receptance": ("<c16", True),
    "transfer_receptance": ("<c16", True),
    "decay_rate_5span": ("<f8", True),
    "decay_rate_en15461": ("<f8", True),
    "decay_rate_unreliable": ("|b1", True),
    "energy_rail": ("<f8", True),
    "energy_bottom": ("<f8", True),
    "energy_upper": ("<f8", True),
    "energy_bottom_rigid": ("<f8", True),
    "energy_bottom_bending": ("<f8", True),
    "energy_upper_rigid": ("<f8", True),
    "energy_upper_bending": ("<f8", True),
}
#: the receptances at the EN 15461 points (nf, points), in one of two forms, one per chunk:
#: their |u|^2 (m^2/N^2), which is all the band procedure reads and what workers send (`compact`:
#: half the bytes of the largest array of a chunk), or complex (m/N), as core.solver gives them
#: and earlier workers and archives have them
EN15461_SQUARED = "en15461_receptance_sq"
EN15461_COMPLEX = "en15461_receptance"
EN15461_FORMS: dict[str, str] = {EN15461_SQUARED: "<f8", EN15461_COMPLEX: "<c16"}


def compact(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """`arrays` (core.solver's, by name) as a worker sends them: the EN 15461 receptances as
    their |u|^2 (core.bands.receptance_squared); in place, and returned."""
    u = arrays.pop(EN15461_COMPLEX, None)
    if u is not None:
        arrays[EN15461_SQUARED] = core_bands.receptance_squared(u)
    return arrays


def en15461_squared(arrays: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """|u|^2 (m^2/N^2) at the EN 15461 points from either form, or None if absent."""
    if EN15461_SQUARED in arrays:
        return np.asarray(arrays[EN15461_SQUARED])
    if EN15461_COMPLEX in arrays:
        return core_bands.receptance_squared(arrays[EN15461_COMPLEX])
    return None
#: arrays present only when forces are asked for: name -> (dtype, ndim)
FORCES: dict[str, tuple[str, int]] = {"pad_forces": ("<c16", 2), "spring_forces": ("<c16", 4)}
POSITION_TOLERANCE_M = 1e-9  # the solver may place the load on its node grid to rounding


_POSITIONS = ("frequency_hz", "z_force", "transfer_z")  # never non-finite
MAX_SINGULAR_SHARE = 0.125  # of a chunk's frequencies that may be singular (lossless parts only)


_CORE_CACHE: OrderedDict[str, Any] = OrderedDict()  # content hash -> variant.to_core()
_CORE_CACHE_SIZE = 256  # variants whose core form is kept: a study's chunks in flight
_CORE_LOCK = threading.Lock()


def _core(variant: Any) -> Any:
    """`variant.to_core()`, kept by content hash (which fixes the physics): each result of a
    variant's chunks is checked against the same track, built and validated once (it cost
    ~0.2 ms a chunk, built three times)."""
    key = getattr(variant, "content_hash", None)
    if not key:
        return variant.to_core()
    with _CORE_LOCK:
        hit = _CORE_CACHE.get(key)
        if hit is not None:
            _CORE_CACHE.move_to_end(key)
            return hit
    hit = variant.to_core()
    with _CORE_LOCK:
        _CORE_CACHE[key] = hit
        while len(_CORE_CACHE) > _CORE_CACHE_SIZE:
            _CORE_CACHE.popitem(last=False)
    return hit


def loss_factors(variant: Any) -> list[float]:
    """Every loss factor of `variant`'s track (rail, pad, ballast; absorber springs and bars)."""
    track = _core(variant)[0]
    losses = [track.rail.loss_factor, track.support.pad_loss_factor,
              track.support.ballast_loss_factor]
    if track.absorber is not None:
        ab = track.absorber
        losses += [ab.loss_factor, ab.bottom.loss_factor, ab.upper.loss_factor]
    return [float(x) for x in losses]


def singular_problem(arrays: Mapping[str, np.ndarray], variant: Any) -> str | None:
    """Why the frequencies `arrays` mark singular cannot be (see the module docstring), or None."""
    singular = _singular(arrays)
    if singular is None:
        return None
    count, n = int(np.count_nonzero(singular)), int(singular.size)
    if min(loss_factors(variant)) > 0.0:
        return (f"it marks {count} of {n} frequencies singular, but every loss factor of the "
                "variant is > 0: a damped track has no singular frequency")
    allowed = max(1, int(MAX_SINGULAR_SHARE * n))
    if count > allowed:
        return (f"it marks {count} of {n} frequencies singular: an undamped resonance hit "
                f"exactly is isolated, at most {allowed} ({MAX_SINGULAR_SHARE:.1%}) per chunk")
    return None


def undamped(variant: Any) -> bool:
    """Whether `variant` (a schemas.variant.Variant) is an infinite track with a zero loss factor
    anywhere, so that its energies may be +infinity in pass bands (see the module docstring)."""
    return bool(_core(variant)[0].infinite) and min(loss_factors(variant)) == 0.0


def en15461_count(variant: Any) -> int:
    """How many EN 15461 points of `variant` lie on its supported track (the columns of its
    EN 15461 receptances)."""
    track, z_force, _ = _core(variant)
    return int(metrics.en15461_points(track, z_force).size)


def _singular(arrays: Mapping[str, np.ndarray]) -> np.ndarray | None:
    """Frequencies the arrays mark singular: point receptance and rail energy NaN, flagged
    unreliable (what core returns at an undamped resonance hit exactly); None if unmarked."""
    try:
        point = np.asarray(arrays["point_receptance"])
        energy = np.asarray(arrays["energy_rail"])
        flag = np.asarray(arrays["decay_rate_unreliable"])
    except KeyError:
        return None
    if point.ndim != 1 or energy.shape != point.shape or flag.shape != point.shape:
        return None
    mask = np.isnan(point) & np.isnan(energy) & flag.astype(bool)
    return mask if mask.any() else None


def non_finite(arrays: Mapping[str, np.ndarray], variant: Any = None) -> str | None:
    """Why `arrays` cannot be archived as values (a NaN or an infinity, named), or None.

    NaN at singular frequencies passes; so does +infinity in energies when `variant` is given and
    `undamped` (see the module docstring)."""
    singular = _singular(arrays)
    infinite_energy = variant is not None and undamped(variant)
    for name, arr in arrays.items():
        a = np.asarray(arr)
        if a.dtype.kind not in "fc":
            continue
        bad = ~np.isfinite(a)
        if not bad.any():
            continue
        if name not in _POSITIONS:
            if singular is not None and a.ndim >= 1 and a.shape[0] == singular.size:
                at = singular.reshape((-1,) + (1,) * (a.ndim - 1))
                bad &= ~(np.isnan(a) & at)
            if infinite_energy and name.startswith("energy_") and a.dtype.kind == "f":
                bad &= ~np.isposinf(a)
        if bad.any():
            return (f"array {name} holds {int(np.count_nonzero(bad))} non-finite value(s) "
                    "(NaN or infinity)")
    return None


def result_problem(arrays: Mapping[str, np.ndarray], variant: Any,
                   frequency_hz: np.ndarray) -> str | None:
    """Why `arrays` do not fit a chunk of `variant` (a schemas.variant.Variant) solved at
    `frequency_hz` (Hz), or None: missing or unknown arrays, dtypes, shapes, the frequencies
    (bitwise), the load and transfer positions (m), non-finite values."""
    forces = bool(variant.outputs.forces)
    expected_z = float(variant.parameters.excitation.z)
    expected_tz = np.asarray(variant.outputs.transfer_z, dtype=np.float64)
    n, nt = int(frequency_hz.size), int(expected_tz.size)
    # forces: the pads' always, the absorber springs' when the track has absorbers
    force_arrays = (["pad_forces"] + (["spring_forces"] if _core(variant)[0].absorber
                                      is not None else [])) if forces else []
    en_forms = [name for name in EN15461_FORMS if name in arrays]
    missing = [name for name in [*REQUIRED, *force_arrays] if name not in arrays]
    if not en_forms:
        missing.append(EN15461_SQUARED)
    if missing:
        return f"arrays missing: {', '.join(missing)}"
    allowed = set(REQUIRED) | set(force_arrays) | set(en_forms[:1])
    unknown = sorted(set(arrays) - allowed)
    if unknown:
        return f"unexpected arrays: {', '.join(unknown)}"
    for name, arr in arrays.items():
        if name in EN15461_FORMS:
            dtype = EN15461_FORMS[name]
            ok_shape = arr.shape == (n, en15461_count(variant))
            want = str((n, en15461_count(variant)))
        elif name in REQUIRED:
            dtype, freq_first = REQUIRED[name]
            shape: tuple[int, ...] | None = (n,) if freq_first else None
            if name == "z_force":
                shape = (1,)
            elif name == "transfer_z":
                shape = (nt,)
            elif name == "transfer_receptance":
                shape = (n, nt)
            ok_shape = arr.shape == shape
            want = str(shape)
        else:
            dtype, ndim = FORCES[name]
            ok_shape = arr.ndim == ndim and arr.shape[0] == n and all(d > 0 for d in arr.shape)
            want = f"{ndim} axes, {n} frequencies first"
        if arr.dtype.str != dtype:
            return f"array {name} has dtype {arr.dtype.str}, expected {dtype}"
        if not ok_shape:
            return f"array {name} has shape {arr.shape}, expected {want}"
    if arrays["frequency_hz"].tobytes() != np.ascontiguousarray(frequency_hz, "<f8").tobytes():
        return "its frequency_hz differ from the chunk's"
    problem = non_finite(arrays, variant) or singular_problem(arrays, variant)
    if problem:
        return problem
    if abs(float(arrays["z_force"][0]) - expected_z) > POSITION_TOLERANCE_M:
        return (f"its load position z_force = {float(arrays['z_force'][0])!r} m differs from the "
                f"variant's {expected_z!r} m")
    if np.any(np.abs(arrays["transfer_z"] - expected_tz) > POSITION_TOLERANCE_M):
        return "its transfer_z positions differ from the variant's"
    return None
