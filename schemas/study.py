"""The study request (the public document), its sweep/variant expansion and the work cap.

The document (SI units; every group optional except `frequencies`, defaults from core.params)::

    {"name": "fig3", "tags": [...],
     "rail": {youngs_modulus, shear_modulus, loss_factor, shear_coefficient, density, area,
              second_moment},
     "pad": {stiffness, loss_factor}, "sleeper": {mass}, "ballast": {stiffness, loss_factor},
     "track": {sleepers_each_side, sleeper_spacing},
     "absorber": null (bare track, the default) | {model: beam | rigid, length, station_spacing,
                 stations, k1, k2, k3, loss_factor, centres,
                 bottom / upper: {bending_stiffness, mass_per_length, loss_factor}
                               | {width, height, youngs_modulus, density, loss_factor, sides}},
     "excitation": {z} | {position: sleeper | midspan},
     "frequencies": {values} | {start, stop, count, spacing: linear | log}
                  | {third_octave: [lowest, highest], per_band: k},
     "outputs": {transfer_z, decay_rate_5span, decay_rate_en15461, energy, rigid_bending,
                 absorber_modes, forces},
     "sweep": {"absorber.length": [0.6, 1.2, 2.4], ...}  |  "variants": [{partial document}, ...]
              |  "optimize": {...}  |  "calibrate": {...},  (schemas.design)
     "noise": {speed_kmh, roughness, ...}}   (rolling noise per variant, schemas.noise)

`StudyRequest.model_validate(doc)` validates the document and resolves it into variants at once, so
every error (a sweep path that names no parameter, a swept value out of bounds, geometry that does
not fit, too much work) is a pydantic ValidationError whose `loc` names the field. The work cap is
`context={"max_work": n}` at validation (default DEFAULT_MAX_WORK) or `check_work(request, n)`.

Over 400 lines on purpose: the document, its one validator that picks the study kind (single,
sweep, variants, optimize, calibrate) and the expansions it calls are one contract, read together;
a design study's trial and bare variants are methods here so that schemas.design_study need not
import back.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    Field,
    PrivateAttr,
    Strict,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    WithJsonSchema,
    field_validator,
    model_validator,
)

from schemas.base import (
    DEFAULT_MAX_WORK,
    MAX_SWEEP_PATHS,
    MAX_SWEEP_VALUES,
    MAX_VARIANTS,
    Loc,
    Model,
    Name,
    relocated,
    validation_error,
)
from schemas.design import CalibrateSpec, OptimizeSpec
from schemas.frequencies import (
    FrequencyGrid,
    FrequencyList,
    FrequencyRange,
    ThirdOctaveBands,
)
from schemas.noise import NoiseSpec
from schemas.outputs import OutputOptions
from schemas.parameters import (
    DEFAULT_EXCITATION,
    AbsorberParams,
    BallastParams,
    BarProperties,
    BarSection,
    Excitation,
    ExcitationPosition,
    ExcitationZ,
    PadParams,
    RailParams,
    SleeperParams,
    TrackParams,
    excitation_z,
)
from schemas.paths import PathError, check_json, check_path, flatten, merge, set_path
from schemas.sweep import NotSeparable, SweepVariants, expand, label_of
from schemas.variant import (
    ResolvedAbsorber,
    ResolvedExcitation,
    ResolvedParameters,
    Variant,
    canonical_json,
)

__all__ = [
    "StudyCase", "StudyRequest", "Variant", "ResolvedParameters", "ResolvedAbsorber",
    "ResolvedExcitation", "RailParams", "PadParams", "SleeperParams", "BallastParams",
    "TrackParams", "AbsorberParams", "BarProperties", "BarSection", "ExcitationZ",
    "ExcitationPosition", "FrequencyList", "FrequencyRange", "ThirdOctaveBands", "OutputOptions",
    "CASE_GROUPS", "DEFAULT_MAX_WORK", "check_work", "total_work",
]

CASE_GROUPS = ("rail", "pad", "sleeper", "ballast", "track", "absorber", "excitation",
               "frequencies", "outputs")
_MAX_REPORTED_ERRORS = 20
_STUDY_KINDS = ("sweep", "variants", "optimize", "calibrate")

JsonValue = Annotated[Any, AfterValidator(check_json)]
SweepPath = Annotated[str, Strict(), Field(min_length=1, max_length=200,
                                           pattern=r"^[a-z][a-z0-9_]*(\.[a-z][a-z0-9_]*)*$")]
SweepValues = Annotated[list[JsonValue], Field(min_length=1, max_length=MAX_SWEEP_VALUES)]
VariantDocument = Annotated[
    dict[str, Any], AfterValidator(check_json),
    WithJsonSchema({"type": "object", "description":
                    "a partial study document (any of " + ", ".join(CASE_GROUPS) + ", and name), "
                    "deep-merged onto the study's own parameters"}),
]
_NAME = TypeAdapter(Name)
MAX_TAGS = 32
Tag = Annotated[str, Strict(), Field(min_length=1, max_length=64, pattern=r"^[^\x00-\x1f\x7f]+$")]


class StudyCase(Model):
    """One case: every parameter group, the frequencies and the outputs."""

    rail: RailParams = Field(default_factory=RailParams)
    pad: PadParams = Field(default_factory=PadParams)
    sleeper: SleeperParams = Field(default_factory=SleeperParams)
    ballast: BallastParams = Field(default_factory=BallastParams)
    track: TrackParams = Field(default_factory=TrackParams)
    absorber: AbsorberParams | None = Field(None, description="null (default): the bare track")
    excitation: Excitation = Field(default_factory=lambda: DEFAULT_EXCITATION,
                                   description="{z: m} or {position: sleeper | midspan}")
    frequencies: FrequencyGrid = Field(
        description="{values: [Hz]}, {start, stop, count, spacing} or {third_octave: [Hz, Hz], "
                    "per_band: k}")
    outputs: OutputOptions = Field(default_factory=OutputOptions)


class StudyRequest(StudyCase):
    """A study: one case, or a parametric set of them (`sweep` or `variants`)."""

    name: Name = Field("study", description="a label for the study")
    tags: list[Tag] = Field(default_factory=list, max_length=MAX_TAGS,
                            description="labels to find the study by (GET /v1/studies?tag=)")
    sweep: dict[SweepPath, SweepValues] | None = Field(
        None, min_length=1, max_length=MAX_SWEEP_PATHS,
        description="dotted parameter path -> values; variants are the cartesian product, the "
                    "last path varying fastest")
    variants: list[VariantDocument] | None = Field(
        None, min_length=1, max_length=MAX_VARIANTS,
        description="explicit variants, each a partial document merged onto this one")

    # Left out of dumps when null, so the documents (and fingerprints) of every other study are
    # what they were before design studies existed.
    optimize: OptimizeSpec | None = Field(
        None, exclude_if=lambda v: v is None,
        description="optimise parameters for objectives (a design study, schemas.design)")
    calibrate: CalibrateSpec | None = Field(
        None, exclude_if=lambda v: v is None,
        description="fit parameters to measured decay rates (a design study)")
    noise: NoiseSpec | None = Field(
        None, exclude_if=lambda v: v is None,
        description="rolling noise in dB(A) from roughness and speed, per variant (schemas.noise)")

    _variants: Sequence[Variant] = PrivateAttr(default_factory=list)

    @model_validator(mode="after")
    def _resolve(self, info: ValidationInfo) -> StudyRequest:
        if self._variants:  # an instance passed where a StudyRequest is expected: done already
            return self
        context = info.context if isinstance(info.context, Mapping) else {}
        max_work = int(context.get("max_work", DEFAULT_MAX_WORK))
        given = [k for k in _STUDY_KINDS if getattr(self, k) is not None]
        if len(given) > 1:
            raise validation_error("StudyRequest", [((k,), "exclusive", (
                f"a study carries at most one of {', '.join(_STUDY_KINDS)}; this one gives "
                f"{' and '.join(given)}"), None) for k in given[1:]])
        if self.optimize is not None or self.calibrate is not None:
            from schemas.design_study import check_design

            self._variants = [_variant(self, 0, None, {})]
            check_design(self, max_work)
        elif self.sweep is not None:
            # context {"case_by_case": True}: the reference expansion (tests compare with it)
            self._variants = (expand_sweep_cases if context.get("case_by_case")
                              else _expand_sweep)(self, self.sweep, max_work)
        elif self.variants is not None:
            self._variants = _expand_variants(self, self.variants, max_work)
        else:
            self._variants = [_variant(self, 0, None, {})]
            check_work(self, max_work)
        return self

    @field_validator("sweep")
    @classmethod
    def _known_paths(cls, sweep: dict[str, list[Any]] | None) -> dict[str, list[Any]] | None:
        # checked with the other fields (not after them), so a document with a misspelt sweep
        # path and another error reports both
        errors = []
        for path in sweep or {}:
            try:
                check_path(StudyCase, path, frozenset(CASE_GROUPS))
            except PathError as exc:
                errors.append(((path,), "sweep_path", str(exc), path))
        if errors:
            raise validation_error("StudyRequest", errors)
        return sweep

    @field_validator("tags")
    @classmethod
    def _distinct_tags(cls, tags: list[str]) -> list[str]:
        if len(set(tags)) != len(tags):
            raise ValueError("tags must be distinct")
        return tags

    def resolve(self) -> Sequence[Variant]:
        """Every variant of the study, fully resolved, in order (index 0..n-1): a list, or for
        a sweep a `schemas.sweep.SweepVariants` that builds each variant when indexed.

        A design study (optimize, calibrate) resolves to its base case; its trials' variants
        come from schemas.design_study.trial_variant as the optimiser asks for them.
        """
        return self._variants if isinstance(self._variants, SweepVariants) \
            else list(self._variants)

    def trial_variant(self, params: Mapping[str, Any], index: int,
                      label: str | None = None) -> Variant:
        """This study's case with `params` (dotted path -> value) set: a design trial's variant.

        PathError or ValidationError (field paths of the case) if the values do not fit."""
        doc = _copy_groups(_base_document(self))
        for path, value in params.items():
            set_path(doc, StudyCase, path, value)
        return _variant(StudyCase.model_validate(doc), index, label or label_of(params),
                        dict(params))

    def bare_variant(self, index: int) -> Variant:
        """This study's case without absorber (the reference of the energy reductions)."""
        doc = _base_document(self)
        doc["absorber"] = None
        return _variant(StudyCase.model_validate(doc), index, "bare track", {"absorber": None})

    @property
    def work(self) -> int:
        """Total frequencies to solve, summed over the variants."""
        return total_work(self._variants)


def _work_loc(request: StudyRequest) -> Loc:
    if request.sweep is not None:
        return ("sweep",)
    if request.variants is not None:
        return ("variants",)
    return ("frequencies",)


def _work_error(request: StudyRequest, work: int, max_work: int, variants: int,
                exact: bool = True) -> ValidationError:
    amount = f"{work}" if exact else f"more than {max_work}"
    return validation_error("StudyRequest", [(
        _work_loc(request), "work_limit",
        f"the study asks for {amount} frequency solutions over {variants} variant(s), more than "
        f"the limit max_work = {max_work}; use fewer frequencies or variants, or split the study",
        None)])


def total_work(variants: Sequence[Variant]) -> int:
    """Sum over variants of their frequency count."""
    if isinstance(variants, SweepVariants):
        return variants.work
    return sum(v.frequency_count for v in variants)


def check_work(request: StudyRequest, max_work: int = DEFAULT_MAX_WORK) -> int:
    """Total work of `request`; a ValidationError (loc: sweep, variants or frequencies) above
    `max_work`."""
    variants = request.resolve()
    work = total_work(variants)
    if work > max_work:
        raise _work_error(request, work, max_work, len(variants))
    return work


def _variant(case: StudyCase, index: int, label: str | None,
             overrides: dict[str, Any]) -> Variant:
    """Resolve one validated case; ValidationError locs are the case's own field paths."""
    try:
        parameters = ResolvedParameters(
            rail=case.rail, pad=case.pad, sleeper=case.sleeper, ballast=case.ballast,
            track=case.track,
            absorber=None if case.absorber is None else ResolvedAbsorber.from_params(case.absorber),
            excitation=ResolvedExcitation(z=excitation_z(case.excitation, case.track)))
        return Variant(index=index, label=label, overrides=overrides, parameters=parameters,
                       frequencies=case.frequencies, outputs=case.outputs)
    except ValidationError as exc:
        raise relocated(exc, "StudyRequest", locate=_case_loc) from None
    except ValueError as exc:
        raise validation_error("StudyRequest", [((), "value_error", str(exc), None)]) from None


def _case_loc(loc: Loc) -> Loc:
    return loc[1:] if loc[:1] == ("parameters",) else loc


def _base_document(request: StudyRequest) -> dict[str, Any]:
    return request.model_dump(include=set(CASE_GROUPS))


def _copy_groups(doc: dict[str, Any]) -> dict[str, Any]:
    # set_path only mutates dicts, so lists (long frequency lists) can be shared.
    return {k: _copy_groups(v) if isinstance(v, dict) else v for k, v in doc.items()}


def _untouched_groups(base: dict[str, Any], touched: set[str]) -> dict[str, Any]:
    """The groups of `base` no sweep path enters, validated once: each variant's case takes
    these instances (validating the same dict again gives the same group) and validates only
    the groups its assignments change. {} (every variant validates everything) if `base` does
    not validate, so its errors are reported per variant as before."""
    try:
        case = StudyCase.model_validate(base)
    except ValidationError:
        return {}
    return {group: getattr(case, group) for group in base if group not in touched}


class _Errors:
    """Collects relocated errors (deduplicated) and raises them once there are enough."""

    def __init__(self) -> None:
        self.items: dict[tuple[Loc, str], tuple[Loc, str, str, Any]] = {}

    def add(self, exc: ValidationError) -> None:
        for err in exc.errors(include_url=False):
            key = (tuple(err["loc"]), err["type"])
            self.items.setdefault(key, (key[0], err["type"], err["msg"], err.get("input")))
        if len(self.items) >= _MAX_REPORTED_ERRORS:
            self.raise_if_any()

    def raise_if_any(self) -> None:
        if self.items:
            raise validation_error("StudyRequest", list(self.items.values()))


def _expand_sweep(request: StudyRequest, sweep: dict[str, list[Any]],
                  max_work: int) -> Sequence[Variant]:
    """The sweep's variants: block by block (schemas.sweep) when that vouches for every one,
    else case by case (`expand_sweep_cases`, which names every error)."""
    checked = _sweep_checks(request, sweep, max_work)
    base = _base_document(request)
    shared = _untouched_groups(base, {p.split(".")[0] for p in sweep})

    def copy_doc(doc: Mapping[str, Any]) -> dict[str, Any]:
        return {k: shared[k] if k in shared else _copy_groups(v) if isinstance(v, dict)
                else v for k, v in doc.items()}

    def set_value(doc: dict[str, Any], path: str, value: Any) -> None:
        set_path(doc, StudyCase, path, value)

    def resolve(doc: Mapping[str, Any]) -> Variant:
        return _variant(StudyCase.model_validate(doc), 0, None, {})

    try:
        return expand(base, sweep, set_value, resolve, copy_doc, max_work)
    except NotSeparable:
        return expand_sweep_cases(request, sweep, max_work, checked=checked)


def _sweep_checks(request: StudyRequest, sweep: dict[str, list[Any]], max_work: int) -> int:
    """The checks before any case is resolved (paths, repeated values, variant count, work
    of an unswept grid); the number of variants."""
    errors = _Errors()
    allowed = frozenset(CASE_GROUPS)
    for path, values in sweep.items():
        try:
            check_path(StudyCase, path, allowed)
        except PathError as exc:
            errors.add(validation_error("StudyRequest", [(("sweep", path), "sweep_path",
                                                          str(exc), path)]))
        seen: dict[bytes, int] = {}
        for j, value in enumerate(values):
            key = canonical_json(value)
            if key in seen:
                errors.add(validation_error("StudyRequest", [(
                    ("sweep", path, j), "sweep_duplicate",
                    f"value repeats {path}[{seen[key]}]", value)]))
            seen.setdefault(key, j)
    errors.raise_if_any()
    count = math.prod(len(values) for values in sweep.values())
    if count > MAX_VARIANTS:
        raise validation_error("StudyRequest", [(("sweep",), "too_many_variants",
                                                 f"the sweep makes {count} variants, more than "
                                                 f"the limit of {MAX_VARIANTS}", None)])
    if not any(p.split(".")[0] == "frequencies" for p in sweep) \
            and count * request.frequencies.count > max_work:
        raise _work_error(request, count * request.frequencies.count, max_work, count)
    return count


def expand_sweep_cases(request: StudyRequest, sweep: dict[str, list[Any]], max_work: int,
                       checked: int | None = None) -> list[Variant]:
    """The sweep's variants, each case validated on its own (the reference the block-wise
    expansion is tested against, and the one that reports errors)."""
    count = _sweep_checks(request, sweep, max_work) if checked is None else checked
    errors = _Errors()
    base = _base_document(request)
    paths = list(sweep)
    shared = _untouched_groups(base, {p.split(".")[0] for p in paths})
    variants: list[Variant] = []
    work = 0
    for index, combo in enumerate(itertools.product(*(enumerate(sweep[p]) for p in paths))):
        assignments = {p: value for p, (_, value) in zip(paths, combo, strict=True)}
        where = [(p, j) for p, (j, _) in zip(paths, combo, strict=True)]

        def locate(loc: Loc, where: list[tuple[str, int]] = where) -> Loc:
            # The swept path sharing the longest prefix with the error names it.
            best, shared = None, 0
            for path, j in where:
                parts = tuple(path.split("."))
                n = next((i for i, (a, b) in enumerate(zip(parts, loc, strict=False)) if a != b),
                         min(len(parts), len(loc)))
                if n > shared:
                    best, shared = (path, j, parts), n
            if best is None:
                return ("sweep", *where[0]) if len(where) == 1 else ("sweep",)
            path, j, parts = best
            return ("sweep", path, j, *(loc[len(parts):] if loc[:len(parts)] == parts else ()))

        label = label_of(assignments)
        note = f"with {label}: "
        doc = {k: shared[k] if k in shared else _copy_groups(v) if isinstance(v, dict) else v
               for k, v in base.items()}
        try:
            for path, value in assignments.items():
                set_path(doc, StudyCase, path, value)
            case = StudyCase.model_validate(doc)
            variant = _variant(case, index, label, dict(assignments))
        except PathError as exc:
            errors.add(validation_error("StudyRequest", [(
                ("sweep", paths[0]) if len(paths) == 1 else ("sweep",), "sweep_path", str(exc),
                None)]))
            continue
        except ValidationError as exc:
            for err in exc.errors(include_url=False):
                field = ".".join(str(part) for part in err["loc"])
                errors.add(validation_error("StudyRequest", [(
                    locate(tuple(err["loc"])), err["type"],
                    f"{note}{field + ': ' if field else ''}{err['msg']}", err.get("input"))]))
            continue
        variants.append(variant)
        work += variant.frequency_count
        if work > max_work:
            raise _work_error(request, work, max_work, count, exact=False)
    errors.raise_if_any()
    first: dict[str, Variant] = {}
    for variant in variants:
        twin = first.setdefault(variant.content_hash, variant)
        if twin is not variant:
            raise validation_error("StudyRequest", [(("sweep",), "sweep_duplicate", (
                f"variants {twin.index} ({twin.label}) and {variant.index} ({variant.label}) "
                "resolve to the same physics"), None)])
    return variants


def _expand_variants(request: StudyRequest, documents: list[dict[str, Any]],
                     max_work: int) -> list[Variant]:
    errors = _Errors()
    base = _base_document(request)
    variants: list[Variant] = []
    work = 0
    for index, document in enumerate(documents):
        overrides = dict(document)
        name = overrides.pop("name", None)
        try:
            label = None if name is None else _NAME.validate_python(name)
        except ValidationError as exc:
            errors.add(relocated(exc, "StudyRequest", prefix=("variants", index, "name")))
            continue
        try:
            case = StudyCase.model_validate(merge(base, overrides, StudyCase))
            flat = flatten(overrides)
            variant = _variant(case, index, label or label_of(flat), flat)
        except ValidationError as exc:
            errors.add(relocated(exc, "StudyRequest", prefix=("variants", index)))
            continue
        variants.append(variant)
        work += variant.frequency_count
        if work > max_work:
            raise _work_error(request, work, max_work, len(documents), exact=False)
    errors.raise_if_any()
    return variants
