"""Bad parameters raise ValueError naming the parameter."""

import numpy as np
import pytest

from core.params import Absorber, Bar, Rail, Support, Track
from core.solver import solve


@pytest.mark.parametrize(
    ("build", "name"),
    [
        (lambda: Support(sleeper_mass=-1.0), "support.sleeper_mass"),
        (lambda: Rail(density=0.0), "rail.density"),
        (lambda: Rail(loss_factor=float("nan")), "rail.loss_factor"),
        (lambda: Bar(bending_stiffness=1e4, mass_per_length=-2.0), "bar.mass_per_length"),
        (lambda: Absorber(stations=10, station_spacing=0.15, length=1.2), "absorber.stations"),
        (lambda: Absorber(model="spring"), "absorber.model"),
        (lambda: Absorber(station_spacing=1e-310), "absorber.station_spacing"),
        (lambda: Absorber(k1=-5.0), "absorber.k1"),
        (lambda: Track(sleepers_each_side=0), "track.sleepers_each_side"),
        (lambda: Track(sleeper_spacing=-0.6), "track.sleeper_spacing"),
    ],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_bad_parameter_is_named(build, name):
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        build()


def test_overlapping_absorbers_are_refused():
    track = Track(sleepers_each_side=5, absorber=Absorber(centres=(0.0, 1.0)))
    with pytest.raises(ValueError, match=r"absorber\.centres"):
        solve(track, [100.0])


@pytest.mark.parametrize("f", [[0.0], [-10.0, 100.0], [np.inf]])
def test_zero_negative_or_infinite_frequency_is_refused(f):
    with pytest.raises(ValueError, match="frequency_hz"):
        solve(Track(sleepers_each_side=5), f)
