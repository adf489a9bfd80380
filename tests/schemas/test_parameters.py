"""Parameter groups: defaults are core's, the mapping to core.params, bounds with locations."""

from __future__ import annotations

import dataclasses
import inspect
import math
import typing

import pytest
from pydantic import ValidationError

from core import params as core
from schemas.parameters import (
    AbsorberParams,
    BallastParams,
    BarProperties,
    BarSection,
    ExcitationPosition,
    ExcitationZ,
    PadParams,
    RailParams,
    SleeperParams,
    TrackParams,
    excitation_z,
)
from schemas.study import StudyRequest
from tests.schemas.conftest import locs

FREQ = {"values": [100.0]}


def _core_defaults(cls: type) -> dict[str, object]:
    return {f.name: f.default for f in dataclasses.fields(cls)
            if f.default is not dataclasses.MISSING}


def test_rail_defaults_are_core_defaults() -> None:
    assert RailParams().model_dump() == _core_defaults(core.Rail)


def test_support_groups_default_to_core_support() -> None:
    support = core.Support()
    assert PadParams().stiffness == support.pad_stiffness
    assert PadParams().loss_factor == support.pad_loss_factor
    assert SleeperParams().mass == support.sleeper_mass
    assert BallastParams().stiffness == support.ballast_stiffness
    assert BallastParams().loss_factor == support.ballast_loss_factor


def test_track_defaults_are_core_defaults() -> None:
    assert TrackParams().sleepers_each_side == core.Track().sleepers_each_side
    assert TrackParams().sleeper_spacing == core.Track().sleeper_spacing


def test_absorber_defaults_are_core_defaults() -> None:
    ours, theirs = AbsorberParams(), core.Absorber()
    for name in ("model", "length", "station_spacing", "stations", "k1", "k2", "k3",
                 "loss_factor", "centres"):
        assert getattr(ours, name) == getattr(theirs, name), name
    assert ours.bottom.to_core() == theirs.bottom
    assert ours.upper.to_core() == theirs.upper
    assert ours.n_stations == theirs.n_stations == 8


def test_bar_section_defaults_are_from_section_defaults() -> None:
    sig = inspect.signature(core.Bar.from_section).parameters
    section = BarSection(width=0.02, height=0.05)
    for name in ("youngs_modulus", "density", "loss_factor", "sides"):
        assert getattr(section, name) == sig[name].default, name
    assert BarProperties(bending_stiffness=1.0, mass_per_length=1.0).loss_factor == \
        core.Bar.loss_factor


def test_section_bar_maps_to_both_sides_of_the_web() -> None:
    bar = BarSection(width=0.02, height=0.05).to_core()
    expected = core.Bar.from_section(0.02, 0.05, sides=2)
    assert bar == expected
    assert bar.mass_per_length == pytest.approx(2 * core.STEEL_DENSITY * 0.02 * 0.05, rel=1e-15)
    one_side = BarSection(width=0.02, height=0.05, sides=1).to_core()
    assert one_side.bending_stiffness == pytest.approx(bar.bending_stiffness / 2, rel=1e-15)


def test_named_positions_are_core_named_positions() -> None:
    literal = typing.get_args(ExcitationPosition.model_fields["position"].annotation)
    assert set(literal) == set(core.NAMED_POSITIONS)
    track = TrackParams(sleeper_spacing=0.65)
    for name, bays in core.NAMED_POSITIONS.items():
        assert excitation_z(ExcitationPosition(position=name), track) == bays * 0.65
    assert excitation_z(ExcitationZ(z=-1.5), track) == -1.5


def test_groups_map_onto_core_track() -> None:
    doc = {"rail": {"density": 7800}, "pad": {"stiffness": 1e8, "loss_factor": 0.3},
           "sleeper": {"mass": 150}, "ballast": {"stiffness": 4e7, "loss_factor": 0.9},
           "track": {"sleepers_each_side": 30, "sleeper_spacing": 0.65},
           "absorber": {"model": "rigid", "k3": 5e5, "stations": 6, "centres": [0.0, 2.6]},
           "frequencies": FREQ}
    track, z, tz = StudyRequest.model_validate(doc).resolve()[0].to_core()
    assert track.rail == core.Rail(density=7800.0)
    assert track.support == core.Support(pad_stiffness=1e8, pad_loss_factor=0.3, sleeper_mass=150,
                                         ballast_stiffness=4e7, ballast_loss_factor=0.9)
    assert (track.sleepers_each_side, track.sleeper_spacing) == (30, 0.65)
    assert track.absorber == core.Absorber(model="rigid", k3=5e5, stations=6,
                                           centres=(0.0, 2.6))
    assert z == pytest.approx(0.325) and tz == ()


@pytest.mark.parametrize(("group", "field", "value"), [
    ("rail", "youngs_modulus", -2.1e11), ("rail", "shear_coefficient", 1.5),
    ("rail", "area", 0), ("rail", "loss_factor", -0.01), ("rail", "density", math.nan),
    ("pad", "stiffness", math.inf), ("pad", "loss_factor", "0.2"), ("sleeper", "mass", True),
    ("ballast", "stiffness", [50e6]), ("track", "sleepers_each_side", 10.0),
    ("track", "sleepers_each_side", 0), ("track", "sleeper_spacing", -0.6),
    ("absorber", "length", 0.0), ("absorber", "model", "soft"), ("absorber", "k3", -1.0),
    ("absorber", "stations", 0), ("absorber", "centres", [math.nan]),
])
def test_out_of_bounds_values_name_their_field(group: str, field: str, value: object) -> None:
    doc = {group: {field: value}, "frequencies": FREQ}
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(doc)
    assert any(loc[:2] == (group, field) for loc in locs(info.value)), locs(info.value)


def test_unknown_fields_are_refused_in_every_group() -> None:
    for group in ("rail", "pad", "sleeper", "ballast", "track", "absorber", "excitation",
                  "outputs", "frequencies"):
        doc = {"frequencies": FREQ, "excitation": {"z": 0.0}, "absorber": {}}
        doc[group] = {**doc.get(group, {}), "colour": "red"}  # type: ignore[dict-item]
        with pytest.raises(ValidationError) as info:
            StudyRequest.model_validate(doc)
        assert any(loc[0] == group for loc in locs(info.value)), (group, locs(info.value))


def test_a_bar_is_given_by_properties_or_by_section_not_both() -> None:
    base = {"frequencies": FREQ}
    mixed = {"absorber": {"bottom": {"bending_stiffness": 1e4, "width": 0.02}}, **base}
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(mixed)
    assert locs(info.value) == [("absorber", "bottom")]
    missing = {"absorber": {"upper": {"width": 0.02}}, **base}
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(missing)
    assert locs(info.value) == [("absorber", "upper", "height")]


def test_stations_must_fit_on_the_bar() -> None:
    with pytest.raises(ValidationError) as info:
        AbsorberParams(length=1.2, station_spacing=0.15, stations=10)
    assert locs(info.value) == [("stations",)]
    assert AbsorberParams(length=1.2, station_spacing=0.15, stations=9).n_stations == 9


def test_station_count_is_capped_with_the_spacing_named() -> None:
    with pytest.raises(ValidationError) as info:
        AbsorberParams(length=2.0, station_spacing=0.002)
    assert locs(info.value) == [("station_spacing",)]


def test_explicit_centres_must_not_overlap() -> None:
    assert AbsorberParams(length=1.2, centres=[2.4, 0.0, 1.2]).centres == [2.4, 0.0, 1.2]
    with pytest.raises(ValidationError) as info:
        AbsorberParams(length=1.2, centres=[2.4, 0.0, 1.1])
    assert locs(info.value) == [("centres", 2)]


def test_absorbers_must_lie_on_the_supported_track() -> None:
    doc = {"track": {"sleepers_each_side": 10}, "absorber": {"centres": [0.0, 5.6]},
           "frequencies": FREQ}
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(doc)
    assert locs(info.value) == [("absorber", "centres", 1)]
    doc["track"] = {"sleepers_each_side": 1}
    doc["absorber"] = {"length": 2.4}
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(doc)
    assert ("absorber", "length") in locs(info.value)


def test_force_and_transfer_points_must_lie_on_the_supported_track() -> None:
    doc = {"track": {"sleepers_each_side": 10}, "excitation": {"z": -6.5},
           "outputs": {"transfer_z": [0.0, 6.0, 6.1]}, "frequencies": FREQ}
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(doc)
    assert set(locs(info.value)) == {("excitation", "z"), ("outputs", "transfer_z", 2)}


def test_excitation_is_z_or_a_named_position() -> None:
    for bad in ({"z": 0.0, "position": "sleeper"}, {}, {"position": "rail-joint"}, "midspan"):
        with pytest.raises(ValidationError) as info:
            StudyRequest.model_validate({"excitation": bad, "frequencies": FREQ})
        assert all(loc[0] == "excitation" for loc in locs(info.value))
