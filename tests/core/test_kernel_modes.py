"""The solver's kernels give the same answers compiled and as plain Python (core.compiled).

The interpreted mode is a second execution of the same source: these tests run every solver path
(infinite and truncated track, bare, beam and rigid absorbers, the fine-station banded absorber,
transfer points, forces, the absorber field) in a fresh process bound to it and compare with
this process's compiled kernels. numba semantics that differ from Python's (integer widths,
math on complex numbers, array aliasing) would show up here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core import compiled
from core.params import Absorber, Track
from core.solver import INTERPRETED_MAX_POINTS, absorber_field, interpreted_is_faster, solve

ROOT = Path(__file__).resolve().parents[2]
FREQUENCIES = [180.0, 1250.0]

#: name -> (track keywords, absorber keywords or None)
CASES: dict[str, tuple[dict, dict | None]] = {
    "bare infinite": ({}, None),
    "beam infinite": ({}, {}),
    "rigid infinite": ({}, {"model": "rigid"}),
    "beam truncated": ({"sleepers_each_side": 6}, {}),
    "fine truncated": ({"sleepers_each_side": 3},
                       {"length": 0.4, "stations": 40, "station_spacing": 0.01,
                        "centres": (0.3,)}),
    "fine infinite": ({}, {"length": 0.4, "stations": 40, "station_spacing": 0.01}),
}

SCRIPT = """
import json, sys
import numpy as np
from core import compiled
assert compiled.bind(sys.argv[2]) == sys.argv[2]
from tests.core.test_kernel_modes import outputs
np.savez(sys.argv[1], **outputs())
print(json.dumps({"mode": compiled.mode(), "numba_imported": "numba" in sys.modules}))
"""


def _track(name: str) -> Track:
    track_kw, absorber_kw = CASES[name]
    absorber = None if absorber_kw is None else Absorber(**absorber_kw)
    return Track(absorber=absorber, **track_kw)


def outputs() -> dict[str, np.ndarray]:
    """Every array the solver gives for CASES at FREQUENCIES, keyed 'case/field'."""
    out: dict[str, np.ndarray] = {}
    for name in CASES:
        track = _track(name)
        r = solve(track, FREQUENCIES, z_force=0.3, transfer_z=(0.0, 4.2), forces=True)
        for field, value in vars(r).items():
            if isinstance(value, np.ndarray) and value.dtype != bool:
                out[f"{name}/{field}"] = value
        if track.absorber is not None:
            f = absorber_field(track, FREQUENCIES, z_force=0.3, nz=7)
            for field, value in vars(f).items():
                if isinstance(value, np.ndarray):
                    out[f"{name}/field.{field}"] = value
    return out


def _python(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    """`python -c code args` in a fresh process."""
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, check=False,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})


def test_interpreted_kernels_agree_with_the_compiled_ones_on_every_solver_path(
        tmp_path: Path) -> None:
    done = _python(SCRIPT, str(tmp_path / "interpreted.npz"), "interpreted")
    assert done.returncode == 0, done.stderr[-3000:]
    said = json.loads(done.stdout.strip().splitlines()[-1])
    assert said == {"mode": "interpreted", "numba_imported": False}
    interpreted = np.load(tmp_path / "interpreted.npz")
    here = outputs()  # this process: compiled (the default; conftest binds nothing)
    assert compiled.mode() == "compiled"
    assert sorted(interpreted.files) == sorted(here)
    assert {k.split("/")[0] for k in here} == set(CASES)
    for key, value in here.items():
        assert np.isfinite(value).all(), key
        np.testing.assert_allclose(interpreted[key], value, rtol=1e-9, atol=1e-30, err_msg=key)


def test_the_first_kernel_call_binds_compiled_and_a_later_bind_changes_nothing() -> None:
    code = """
from core import compiled
from core.params import Track
from core.solver import solve
assert compiled.mode() is None
solve(Track(), [300.0])
print(compiled.mode(), compiled.bind("interpreted"))
"""
    done = _python(code)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == ["compiled", "compiled"]


def test_an_unknown_mode_is_refused_even_once_bound() -> None:
    with pytest.raises(ValueError, match="'fast' is not a kernel mode; use one of compiled, "
                                         "interpreted"):
        compiled.bind("fast")  # type: ignore[arg-type]


@pytest.mark.parametrize(("work", "expected"), [
    ([(Track(), 1)], True),
    ([(Track(absorber=Absorber()), INTERPRETED_MAX_POINTS)], True),
    ([(Track(absorber=Absorber()), INTERPRETED_MAX_POINTS + 1)], False),
    ([(Track(), 4), (Track(absorber=Absorber()), 5)], False),  # points add over variants
    ([(Track(sleepers_each_side=20), 1)], False),  # truncated: 40-700 ms a frequency
    ([(_track("fine infinite"), 1)], False),  # banded absorber: seconds a frequency
])
def test_only_small_studies_on_cheap_paths_are_worth_interpreting(work: list, expected: bool
                                                                   ) -> None:
    assert interpreted_is_faster(work) is expected
