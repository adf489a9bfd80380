"""What a chunk result must hold to fit its task: every array, its dtype, shape and finiteness.

The coordinator checks each result against the task it leased (a result is bus input: anyone on
the bus can publish one), and the worker checks its own solver output with `non_finite` before
publishing, so a solver that yields NaN or infinity fails the chunk with a clear reason instead of
archiving it. The arrays are those of `core.solver.Response.arrays()` (docs/contracts.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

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
#: arrays present only when forces are asked for: name -> (dtype, ndim)
FORCES: dict[str, tuple[str, int]] = {"pad_forces": ("<c16", 2), "spring_forces": ("<c16", 4)}
POSITION_TOLERANCE_M = 1e-9  # the solver may place the load on its node grid to rounding


def non_finite(arrays: Mapping[str, np.ndarray]) -> str | None:
    """Why `arrays` cannot be archived as values (a NaN or an infinity, named), or None."""
    for name, arr in arrays.items():
        a = np.asarray(arr)
        if a.dtype.kind in "fc" and not np.isfinite(a).all():
            bad = int(np.count_nonzero(~np.isfinite(a)))
            return f"array {name} holds {bad} non-finite value(s) (NaN or infinity)"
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
    missing = [name for name in REQUIRED if name not in arrays]
    if forces and "pad_forces" not in arrays:
        missing.append("pad_forces")
    if missing:
        return f"arrays missing: {', '.join(missing)}"
    allowed = set(REQUIRED) | (set(FORCES) if forces else set())
    unknown = sorted(set(arrays) - allowed)
    if unknown:
        return f"unexpected arrays: {', '.join(unknown)}"
    for name, arr in arrays.items():
        if name in REQUIRED:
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
    problem = non_finite(arrays)
    if problem:
        return problem
    if abs(float(arrays["z_force"][0]) - expected_z) > POSITION_TOLERANCE_M:
        return (f"its load position z_force = {float(arrays['z_force'][0])!r} m differs from the "
                f"variant's {expected_z!r} m")
    if np.any(np.abs(arrays["transfer_z"] - expected_tz) > POSITION_TOLERANCE_M):
        return "its transfer_z positions differ from the variant's"
    return None
