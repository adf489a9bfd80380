"""Bad parameters raise ValueError naming the parameter."""

import numpy as np
import pytest

from core.errors import ParameterError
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
    with pytest.raises(ParameterError, match=name.replace(".", r"\.")) as exc:
        build()
    assert exc.value.path == name
    assert isinstance(exc.value, ValueError)


def test_overlapping_absorbers_are_refused_where_they_are_built():
    with pytest.raises(ParameterError, match=r"absorber\.centres") as exc:
        Absorber(centres=(0.0, 1.0))
    assert exc.value.path == "absorber.centres"


@pytest.mark.parametrize("f", [[0.0], [-10.0, 100.0], [np.inf]])
def test_zero_negative_or_infinite_frequency_is_refused(f):
    with pytest.raises(ValueError, match="frequency_hz"):
        solve(Track(sleepers_each_side=5), f)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"centres": ()}, "absorber.centres"),
        ({"centres": 5.0}, "absorber.centres"),
        ({"stations": 2.5}, "absorber.stations"),
        ({"k1": True}, "absorber.k1"),
    ],
    ids=["no-centres", "scalar-centres", "fractional-stations", "bool-stiffness"],
)
def test_malformed_absorber_values_are_named(kwargs, name):
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        Absorber(**kwargs)


def test_numpy_integers_are_whole_numbers_and_bools_are_not():
    assert Track(sleepers_each_side=np.int64(5)).sleepers_each_side == 5
    with pytest.raises(ValueError, match="track.sleepers_each_side"):
        Track(sleepers_each_side=True)


@pytest.mark.parametrize(
    "z", [3.0, 2.95, 5.0, -5.0], ids=["last-support", "near-end", "off", "off-left"]
)
def test_a_load_without_decay_points_on_the_track_is_refused(z):
    with pytest.raises(ValueError, match="z_force"):
        solve(Track(sleepers_each_side=5), [100.0], z)


def test_non_positive_block_is_refused():
    with pytest.raises(ValueError, match="block"):
        solve(Track(sleepers_each_side=5), [100.0], block=0)
