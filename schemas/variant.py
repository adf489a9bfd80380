"""A fully resolved variant of a study: explicit physics, its core mapping and its content hash."""

from __future__ import annotations

import hashlib
import json
import re
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, Field, PrivateAttr, model_validator

from core import params as core
from core.errors import ParameterError
from schemas.base import Coordinate, Count, Loc, Model, Name, Real, validation_error
from schemas.frequencies import FrequencyGrid
from schemas.outputs import OutputOptions
from schemas.parameters import (
    STUDY_MAX_STATIONS,
    AbsorberParams,
    BallastParams,
    BarProperties,
    PadParams,
    RailParams,
    SleeperParams,
    TrackParams,
    absorber_loc,
)
from schemas.paths import check_json

HASH_VERSION = "railsweep.variant/1"
#: core.Support's fields and where a study document holds each: the one translation of the names
SUPPORT_FIELDS: dict[str, tuple[str, str]] = {
    "pad_stiffness": ("pad", "stiffness"), "pad_loss_factor": ("pad", "loss_factor"),
    "sleeper_mass": ("sleeper", "mass"), "ballast_stiffness": ("ballast", "stiffness"),
    "ballast_loss_factor": ("ballast", "loss_factor"),
}


class ResolvedAbsorber(AbsorberParams):
    """An absorber with every default filled in: station count, k3 and bar properties explicit."""

    stations: Count = Field(ge=1, le=STUDY_MAX_STATIONS,
                            description="number of attachment stations")
    k3: Real = Field(gt=0, le=1e12, description="rail-upper bar, N/m")
    bottom: BarProperties = Field(description="bottom bar")
    upper: BarProperties = Field(description="upper bar")

    @classmethod
    def from_params(cls, absorber: AbsorberParams) -> ResolvedAbsorber:
        bars = {}
        for name in ("bottom", "upper"):
            bar = getattr(absorber, name).to_core()
            bars[name] = BarProperties(bending_stiffness=bar.bending_stiffness,
                                       mass_per_length=bar.mass_per_length,
                                       loss_factor=bar.loss_factor)
        return cls(model=absorber.model, length=absorber.length,
                   station_spacing=absorber.station_spacing, stations=absorber.n_stations,
                   k1=absorber.k1, k2=absorber.k2,
                   k3=absorber.k3 if absorber.k3 is not None else core.default_k3(absorber.k2),
                   loss_factor=absorber.loss_factor, centres=absorber.centres, **bars)

    def to_core(self) -> core.Absorber:
        return core.Absorber(
            model=self.model, length=self.length, station_spacing=self.station_spacing,
            stations=self.stations, k1=self.k1, k2=self.k2, k3=self.k3,
            loss_factor=self.loss_factor, bottom=self.bottom.to_core(), upper=self.upper.to_core(),
            centres=None if self.centres is None else tuple(self.centres))


class ResolvedExcitation(Model):
    """Position of the unit force on the rail."""

    z: Coordinate = Field(description="force position, m")


class ResolvedParameters(Model):
    """Every physical parameter of one variant, explicit."""

    rail: RailParams
    pad: PadParams
    sleeper: SleeperParams
    ballast: BallastParams
    track: TrackParams
    absorber: ResolvedAbsorber | None = Field(description="null: the bare track")
    excitation: ResolvedExcitation

    def to_core_track(self) -> core.Track:
        support = core.Support(**{name: getattr(getattr(self, group), field)
                                  for name, (group, field) in SUPPORT_FIELDS.items()})
        return core.Track(
            rail=core.Rail(**self.rail.model_dump(exclude={"profile", "profile_overrides"})),
            support=support,
            sleepers_each_side=self.track.sleepers_each_side,
            sleeper_spacing=self.track.sleeper_spacing,
            absorber=None if self.absorber is None else self.absorber.to_core())


def _canonical(value: Any) -> Any:
    if isinstance(value, float):
        return value + 0.0  # -0.0 and 0.0 are the same physics
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    return value


def canonical_json(value: Any) -> bytes:
    """Canonical JSON bytes: sorted keys, no spaces, shortest float repr, no NaN."""
    return json.dumps(_canonical(value), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=True, allow_nan=False).encode()


def json_sha256(value: Any) -> str:
    """sha256 (hex) of `canonical_json(value)`: the one content digest of JSON documents."""
    return hashlib.sha256(canonical_json(value)).hexdigest()


def frequency_digest(frequency_hz: np.ndarray) -> str:
    """sha256 of the float64 little-endian bytes of a frequency array."""
    return hashlib.sha256(np.ascontiguousarray(frequency_hz, dtype="<f8").tobytes()).hexdigest()


_NEGATIVE_ZERO = re.compile(rb"-0\.0(?=[,\]}]|$)")


def content_hash(parameters: ResolvedParameters, frequency_hz: np.ndarray,
                 outputs: OutputOptions) -> str:
    """sha256 of the canonical JSON of the resolved physics, the frequencies and the outputs.

    The models' JSON has a fixed key order (their field order, versioned by HASH_VERSION) and
    Python's shortest float repr; -0.0 is written as 0.0 (the same physics).
    """
    return content_hash_from(parameters.model_dump_json(), outputs.model_dump_json(),
                             frequency_hz.size, frequency_digest(frequency_hz))


def content_hash_from(parameters_json: str, outputs_json: str, frequency_count: int,
                      frequencies_digest: str) -> str:
    """`content_hash` from its parts: the parameters' and outputs' model JSON, the number of
    frequencies and their `frequency_digest` (a sweep's variants share a grid's digest)."""
    digest = hashlib.sha256(HASH_VERSION.encode())
    for part in (parameters_json, outputs_json):
        digest.update(b"\n" + _NEGATIVE_ZERO.sub(b"0.0", part.encode()))
    digest.update(f"\n{frequency_count}\n{frequencies_digest}".encode())
    return digest.hexdigest()


def _core_loc(exc: ParameterError) -> Loc:
    """Schema location of a core error, from the dotted path of a `core.errors.ParameterError`."""
    if "." not in exc.path:
        return ("parameters",)
    group, name = exc.path.split(".", 1)
    if group == "support" and name in SUPPORT_FIELDS:
        return ("parameters", *SUPPORT_FIELDS[name])
    if group == "absorber" and (loc := absorber_loc(exc)):
        return ("parameters", "absorber", *loc)
    if group in ("rail", "track", "absorber"):
        return ("parameters", group, name)
    if group == "bar":
        return ("parameters", "absorber")
    return ("parameters",)


class Variant(Model):
    """One fully resolved case of a study, ready for the solver (`to_core`)."""

    index: Count = Field(0, ge=0, description="position of the variant in its study")
    label: Name | None = Field(None, description="variant name, or the swept values")
    overrides: Annotated[dict[str, Any], AfterValidator(check_json)] = Field(
        default_factory=dict, description="dotted parameter paths this variant sets, and values")
    parameters: ResolvedParameters
    frequencies: FrequencyGrid
    outputs: OutputOptions
    content_hash: str = Field("", pattern=r"^([0-9a-f]{64})?$",
                              description="sha256 of the canonical resolved physics, frequencies "
                                          "and outputs; computed when empty, checked otherwise")

    _checked: bool = PrivateAttr(False)

    @model_validator(mode="after")
    def _consistent(self) -> Variant:
        if self._checked:  # an instance passed where a Variant is expected: checked already
            return self
        self._check_geometry()
        try:
            self.to_core()
        except ParameterError as exc:
            raise validation_error("Variant", [(_core_loc(exc), "core", str(exc), None)]) \
                from None
        digest = content_hash(self.parameters, self.frequency_hz, self.outputs)
        if not self.content_hash:
            object.__setattr__(self, "content_hash", digest)
        elif self.content_hash != digest:
            raise validation_error("Variant", [(("content_hash",), "content_hash",
                                                "does not match the variant's content "
                                                f"(expected {digest})", self.content_hash)])
        self._checked = True
        return self

    def _check_geometry(self) -> None:
        p = self.parameters
        half = p.track.supported_half_length
        errors: list[tuple[Loc, str, str, Any]] = []
        where = (f"inside the supported track |z| <= {half:.6g} m "
                 f"(sleepers_each_side * sleeper_spacing)")
        if abs(p.excitation.z) > half:
            errors.append((("parameters", "excitation", "z"), "geometry",
                           f"the force at z = {p.excitation.z} m must be {where}",
                           p.excitation.z))
        for i, z in enumerate(self.outputs.transfer_z):
            if abs(z) > half:
                errors.append((("outputs", "transfer_z", i), "geometry",
                               f"the transfer point z = {z} m must be {where}", z))
        a = p.absorber
        if a is not None:
            if a.length > 2 * half:
                errors.append((("parameters", "absorber", "length"), "geometry",
                               f"an absorber of {a.length} m does not fit on the supported track "
                               f"of {2 * half:.6g} m", a.length))
            for i, c in enumerate(a.centres or ()):
                if abs(c) + a.length / 2 > half:
                    errors.append((("parameters", "absorber", "centres", i), "geometry",
                                   f"the absorber centred at {c} m must lie {where}", c))
        if errors:
            raise validation_error("Variant", errors)

    @property
    def frequency_hz(self) -> np.ndarray:
        """The variant's frequencies, Hz, float64, strictly increasing."""
        return self.frequencies.values_hz()

    @property
    def frequency_count(self) -> int:
        return self.frequencies.count

    def to_core(self) -> tuple[core.Track, float, tuple[float, ...]]:
        """(core Track, force position z_force in m, transfer positions in m) for core.solver."""
        return (self.parameters.to_core_track(), self.parameters.excitation.z,
                tuple(self.outputs.transfer_z))
