"""The results document `{"study": ..., "variants": [...]}` and its builder from solver arrays.

Per variant: the resolved parameters, `frequency_hz` and every requested output along it. Complex
values are `{"re": [...], "im": [...]}` (receptances in m/N). A value that is not (yet) known is
`null`: frequencies whose chunk has not arrived (listed in `missing` as [start, stop) index ranges)
and non-finite solver values (JSON has no NaN). Pad and spring forces are kept in the archive only.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, MutableMapping, Sequence
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator

from core.absorber.modes import absorber_modes
from core.errors import DataError
from schemas.bands import BandValues, band_values
from schemas.base import ACCEPTED_MAX_WORK, Count, Model, Name
from schemas.chunk_check import compact
from schemas.noise import NoiseResult, NoiseSpec, variant_noise
from schemas.outputs import OutputOptions
from schemas.status import StudyState
from schemas.study import StudyRequest
from schemas.variant import ResolvedParameters, Variant

RESULTS_VERSION = 1

Series = list[float | None]
ChunkArrays = Mapping[str, np.ndarray]

_SCALAR_ARRAYS = ("z_force", "transfer_z")
_ARCHIVE_ONLY = ("pad_forces", "spring_forces")  # large; kept in the archive, not the document


class ChunkMismatch(DataError):
    """Solver arrays that do not belong to the variant they are assembled into."""


class ComplexSeries(Model):
    """A complex quantity along frequency: real and imaginary parts."""

    re: Series
    im: Series

    @model_validator(mode="after")
    def _same_length(self) -> ComplexSeries:
        if len(self.re) != len(self.im):
            raise ValueError(f"re has {len(self.re)} values, im {len(self.im)}")
        return self


class TransferReceptance(ComplexSeries):
    """Receptance (m/N) at rail position `z` for the force at the variant's excitation."""

    z: float = Field(description="response position on the rail, m")


class Energy(Model):
    """Vibration energy, integral of |v|^2 dz per N^2 of force (m^3/s^2/N^2), along frequency."""

    rail: Series = Field(description="rail over the supported length")
    bottom_bar: Series | None = Field(None, description="bottom bars of all absorbers")
    upper_bar: Series | None = Field(None, description="upper bars of all absorbers")


class RigidBendingSplit(Model):
    """One bar's energy (same unit as Energy) split into rigid-body (modes 1-2) and bending."""

    rigid: Series
    bending: Series


class RigidBending(Model):
    """Rigid-body and bending parts of the bars' energy."""

    bottom_bar: RigidBendingSplit
    upper_bar: RigidBendingSplit


class AbsorberModesResult(Model):
    """Absorber natural frequencies with the rail held fixed (paper Table 1), up to the highest
    frequency of the variant."""

    frequency_hz: list[float]
    bar: list[str] = Field(description="bar carrying most of the modal mass: bottom | upper")
    kind: list[str] = Field(description="translation, rotation or bending-k")
    rigid: list[bool]


class VariantResult(Model):
    """The outputs of one variant along its frequencies (null where not known)."""

    index: Count = Field(ge=0)
    label: Name | None = None
    content_hash: str = Field(pattern=r"^[0-9a-f]{64}$")
    overrides: dict[str, Any] = Field(default_factory=dict)
    parameters: ResolvedParameters
    track_model: Literal["infinite", "truncated"] = Field(
        description="infinite: exact periodic track without end; truncated: 2 Ns + 1 supports "
                    "with free rail beyond (the paper's model)")
    outputs: OutputOptions
    complete: bool = Field(description="every frequency computed")
    missing: list[list[int]] = Field(
        default_factory=list, description="[start, stop) index ranges of frequencies not computed")
    frequency_hz: list[float]
    point_receptance: ComplexSeries = Field(description="at the force, m/N")
    transfer_receptance: list[TransferReceptance] = Field(default_factory=list)
    decay_rate_5span_db_per_m: Series | None = None
    decay_rate_en15461_db_per_m: Series | None = None
    decay_rate_unreliable: list[bool | None] | None = None
    energy: Energy | None = None
    rigid_bending: RigidBending | None = None
    absorber_modes: AbsorberModesResult | None = None
    bands: BandValues | None = Field(
        None, description="one-third-octave band values (null if no band holds a frequency)")
    noise: NoiseResult | None = Field(
        None, exclude_if=lambda v: v is None,
        description="rolling noise per wheel (when the study asks for it and every frequency is "
                    "in; schemas.noise)")

    @model_validator(mode="after")
    def _lengths(self) -> VariantResult:
        n = len(self.frequency_hz)
        series: list[tuple[str, Sequence[Any] | None]] = [
            ("point_receptance", self.point_receptance.re),
            ("decay_rate_5span_db_per_m", self.decay_rate_5span_db_per_m),
            ("decay_rate_en15461_db_per_m", self.decay_rate_en15461_db_per_m),
            ("decay_rate_unreliable", self.decay_rate_unreliable),
        ]
        series += [(f"transfer_receptance[{i}]", t.re)
                   for i, t in enumerate(self.transfer_receptance)]
        if self.energy is not None:
            series += [(f"energy.{k}", getattr(self.energy, k))
                       for k in ("rail", "bottom_bar", "upper_bar")]
        for name, values in series:
            if values is not None and len(values) != n:
                raise ValueError(f"{name} has {len(values)} values for {n} frequencies")
        return self


class StudyInfo(Model):
    """The study the results belong to."""

    id: str | None = Field(None, description="study id given by the coordinator")
    name: str
    status: StudyState | None = None
    complete: bool = Field(description="every variant complete")
    request: StudyRequest

    @field_validator("request", mode="before")
    @classmethod
    def _accepted_request(cls, value: Any, info: ValidationInfo) -> Any:
        # A study that was accepted once (under its server's max_work) stays readable.
        if isinstance(value, dict):
            context = dict(info.context) if isinstance(info.context, Mapping) else {}
            context.setdefault("max_work", ACCEPTED_MAX_WORK)
            return StudyRequest.model_validate(value, context=context)
        return value


class ResultsDocument(Model):
    """A study's results: `{"study": ..., "variants": [...]}`."""

    version: int = RESULTS_VERSION
    study: StudyInfo
    variants: list[VariantResult]


def _series(values: np.ndarray, known: np.ndarray) -> list[Any]:
    """JSON list of a real or boolean array: None where not `known` or not finite."""
    ok = known if values.dtype == bool else known & np.isfinite(values)
    if ok.all():
        return values.tolist()
    return [v if k else None for v, k in zip(values.tolist(), ok.tolist(), strict=True)]


def _complex(values: np.ndarray, known: np.ndarray) -> dict[str, list[Any]]:
    ok = known & np.isfinite(values)
    return {"re": _series(values.real, ok), "im": _series(values.imag, ok)}


def _ranges(known: np.ndarray) -> list[list[int]]:
    gaps: list[list[int]] = []
    start = None
    for i, ok in enumerate(known.tolist()):
        if not ok and start is None:
            start = i
        elif ok and start is not None:
            gaps.append([start, i])
            start = None
    if start is not None:
        gaps.append([start, int(known.size)])
    return gaps


def assemble(variant: Variant, chunks: Iterable[ChunkArrays]) -> tuple[dict[str, np.ndarray],
                                                                       np.ndarray]:
    """Join solver arrays (core.solver.Response.arrays(), any frequency subsets) on the variant's
    frequency grid: (arrays with nan where unknown, boolean mask of known frequencies).

    Each chunk is placed by its own `frequency_hz`; ChunkMismatch if those are not frequencies of
    the variant, or if its shapes, z_force or transfer_z disagree with the variant.
    """
    f = variant.frequency_hz
    known = np.zeros(f.size, dtype=bool)
    out: dict[str, np.ndarray] = {}
    _, z_force, transfer_z = variant.to_core()
    for chunk in chunks:
        if "frequency_hz" not in chunk:
            raise ChunkMismatch("solver arrays lack frequency_hz")
        cf = np.asarray(chunk["frequency_hz"], dtype=np.float64).ravel()
        pos = np.searchsorted(f, cf)
        hi, lo = np.clip(pos, 0, f.size - 1), np.clip(pos - 1, 0, f.size - 1)
        idx = np.where(np.abs(f[hi] - cf) <= np.abs(f[lo] - cf), hi, lo)
        off = np.abs(f[idx] - cf) > 1e-12 * np.abs(cf)
        if off.any():
            raise ChunkMismatch(f"{cf[off][0]} Hz is not a frequency of variant {variant.index}")
        if "z_force" in chunk and not np.allclose(np.ravel(chunk["z_force"]), z_force,
                                                  rtol=0, atol=1e-12):
            raise ChunkMismatch(f"arrays computed for z_force {np.ravel(chunk['z_force'])} m, "
                                f"variant {variant.index} has {z_force} m")
        if "transfer_z" in chunk and not (
                np.size(chunk["transfer_z"]) == len(transfer_z)
                and np.allclose(np.ravel(chunk["transfer_z"]), transfer_z, rtol=0, atol=1e-12)):
            raise ChunkMismatch(f"arrays computed for transfer_z {np.ravel(chunk['transfer_z'])}"
                                f" m, variant {variant.index} asks for {list(transfer_z)} m")
        # one EN 15461 form (|u|^2) whatever an earlier worker or an in-process solve gave
        for name, value in compact(dict(chunk)).items():
            if name in _SCALAR_ARRAYS or name in _ARCHIVE_ONLY or name == "frequency_hz":
                continue
            arr = np.asarray(value)
            if arr.ndim == 0 or arr.shape[0] != cf.size:
                raise ChunkMismatch(f"{name} has shape {arr.shape} for {cf.size} frequencies")
            if name not in out:
                shape = (f.size, *arr.shape[1:])
                out[name] = (np.zeros(shape, dtype=bool) if arr.dtype == bool else
                             np.full(shape, np.nan, dtype=np.result_type(arr.dtype, np.float64)))
            elif out[name].shape[1:] != arr.shape[1:]:
                raise ChunkMismatch(f"{name} has shape {arr.shape[1:]} per frequency in one chunk "
                                    f"and {out[name].shape[1:]} in another")
            out[name][idx] = arr
        known[idx] = True
    return out, known


#: Absorber modes already computed, by variant content hash (a study keeps one: see `modes`).
ModesCache = MutableMapping[str, dict[str, Any] | None]


def _modes(variant: Variant, cache: ModesCache | None = None) -> dict[str, Any] | None:
    if not variant.outputs.absorber_modes:
        return None
    if cache is not None and variant.content_hash in cache:
        return cache[variant.content_hash]
    track, _, _ = variant.to_core()
    out = None if track.absorber is None else _modes_of(track.absorber, variant)
    if cache is not None:
        cache[variant.content_hash] = out
    return out


def _modes_of(absorber: Any, variant: Variant) -> dict[str, Any]:
    modes = absorber_modes(absorber, max_hz=float(variant.frequency_hz.max()))
    return {"frequency_hz": modes.frequency_hz.tolist(), "bar": list(modes.bar),
            "kind": list(modes.kind), "rigid": [bool(r) for r in modes.rigid]}


def build_variant_result(variant: Variant,
                         chunks: Iterable[ChunkArrays] | ChunkArrays | None = None,
                         modes: ModesCache | None = None,
                         noise: NoiseSpec | None = None) -> dict[str, Any]:
    """The JSON results of one variant from its solver arrays (one dict or several chunks).

    Frequencies no chunk covers are null and listed in `missing`. `modes` (by content hash)
    keeps the absorber modes computed once for every later document of the same study.
    `noise`: the study's noise group; the document then has `noise` (null until complete).
    """
    if chunks is None:
        chunks = ()
    elif isinstance(chunks, Mapping):
        chunks = (chunks,)
    arrays, known = assemble(variant, chunks)
    opts = variant.outputs
    nf = known.size

    def real(name: str) -> list[Any]:
        arr = arrays.get(name)
        return [None] * nf if arr is None else _series(arr, known)

    def cplx(arr: np.ndarray | None) -> dict[str, list[Any]]:
        return {"re": [None] * nf, "im": [None] * nf} if arr is None else _complex(arr, known)

    doc: dict[str, Any] = {
        "index": variant.index, "label": variant.label, "content_hash": variant.content_hash,
        "overrides": variant.overrides,
        "parameters": variant.parameters.model_dump(mode="json"),
        "track_model": variant.parameters.track.track_model,
        "outputs": opts.model_dump(mode="json"),
        "complete": bool(known.all()), "missing": _ranges(known),
        "frequency_hz": variant.frequency_hz.tolist(),
        "point_receptance": cplx(arrays.get("point_receptance")),
        "transfer_receptance": [], "decay_rate_5span_db_per_m": None,
        "decay_rate_en15461_db_per_m": None, "decay_rate_unreliable": None, "energy": None,
        "rigid_bending": None, "absorber_modes": None,
    }
    transfer = arrays.get("transfer_receptance")
    doc["transfer_receptance"] = [
        {"z": z, **cplx(None if transfer is None else transfer[:, i])}
        for i, z in enumerate(opts.transfer_z)]
    if opts.decay_rate_5span:
        doc["decay_rate_5span_db_per_m"] = real("decay_rate_5span")
    if opts.decay_rate_en15461:
        doc["decay_rate_en15461_db_per_m"] = real("decay_rate_en15461")
    if opts.decay_rate_5span or opts.decay_rate_en15461:
        doc["decay_rate_unreliable"] = real("decay_rate_unreliable")
    bars = variant.parameters.absorber is not None
    if opts.energy:
        doc["energy"] = {"rail": real("energy_rail"),
                         "bottom_bar": real("energy_bottom") if bars else None,
                         "upper_bar": real("energy_upper") if bars else None}
    if opts.rigid_bending and bars:
        doc["rigid_bending"] = {
            f"{bar}_bar": {part: real(f"energy_{bar}_{part}") for part in ("rigid", "bending")}
            for bar in ("bottom", "upper")}
    doc["absorber_modes"] = _modes(variant, modes)
    doc["bands"] = band_values(variant, arrays, known)
    if noise is not None:
        doc["noise"] = (variant_noise(noise, variant.to_core()[0],
                                      {"frequency_hz": variant.frequency_hz, **arrays})
                        if known.all() and arrays else None)
    return doc


def build_results_document(
        request: StudyRequest,
        arrays: Mapping[int | str, Iterable[ChunkArrays] | ChunkArrays | None] | None = None,
        *, study_id: str | None = None, status: StudyState | None = None,
        variants: Sequence[Variant] | None = None,
        modes: ModesCache | None = None) -> dict[str, Any]:
    """The results document of `request` (JSON-ready dict; validates as ResultsDocument).

    `arrays` maps a variant's index (or its content hash, shared by identical variants) to its
    solver arrays: one `Response.arrays()` dict or a list of chunk dicts. Variants without arrays
    come out with every value null. `variants` defaults to `request.resolve()`.
    """
    arrays = arrays or {}
    variants = request.resolve() if variants is None else variants
    docs = []
    for v in variants:
        source = arrays.get(v.index)
        if source is None:
            source = arrays.get(v.content_hash)
        docs.append(build_variant_result(v, source, modes, request.noise))
    return {
        "version": RESULTS_VERSION,
        "study": study_head(request, study_id, status, all(d["complete"] for d in docs)),
        "variants": docs,
    }


def study_head(request: StudyRequest, study_id: str | None, status: StudyState | None,
               complete: bool) -> dict[str, Any]:
    """The results document's `study` object: `complete` when every variant is."""
    return {"id": study_id, "name": request.name, "status": status, "complete": complete,
            "request": request.model_dump(mode="json")}
