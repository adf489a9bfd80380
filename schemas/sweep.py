"""A sweep's variants, validated by blocks and made on demand: `SweepVariants`.

A sweep of n paths makes the cartesian product of their values. Checking each product case
(pydantic, then core's rules, then the content hash) cost ~240 us a variant: 2.4 s for 10^4, and a
list of 10^4 Variants held ~38 MB. Most of that is needless, because which checks a value meets
depends on few other fields. The swept paths are put in blocks of paths that some check reads
together (`blocks`); every product case of one block is validated, with the other blocks at their
first values. A check reading one block only then gives, for any combination, the answer it gave
for that block's part of it, so the whole product is valid exactly when every block's cases are:
a 100 x 100 sweep of pad stiffness and pad loss factor validates 200 cases, not 10^4.

Which fields a check reads together (the one claim this rests on; tests/test_sweep.py holds the
model validators of the field-separable groups to it and compares every variant with the case-by-
case expansion):
- pad, sleeper and ballast (`FIELD_SEPARABLE`): each field is bounded on its own (its unit parsed
  on its own, core.Support checks each positive), so each swept field is a block of its own;
- track, excitation, outputs and absorber: the geometry checks (force, transfer points and
  absorber on the supported track, the force position from a sleeper or midspan) read them
  together, so their paths are one block (`GEOMETRY`);
- rail (a named profile sets several fields) and frequencies: a block per group.

A sweep whose block cases do not all validate, or whose variants are too much work or repeat the
same physics, is expanded case by case again by the caller, which reports every error as before.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, overload

import numpy as np

from core.errors import RailsweepError
from schemas.base import MAX_NAME_LENGTH
from schemas.variant import Variant, content_hash_from, frequency_digest

#: groups whose fields are each checked alone: a swept field of one is a block of its own
FIELD_SEPARABLE = ("pad", "sleeper", "ballast")
#: groups the geometry checks read together: one block
GEOMETRY = ("track", "excitation", "outputs", "absorber")
#: the fields of Variant.parameters (the other groups, frequencies and outputs, are the Variant's)
PARAMETER_GROUPS = ("rail", "pad", "sleeper", "ballast", "track", "absorber", "excitation")

#: validates one case: the full study-case document -> its Variant (index 0, no label);
#: raises pydantic's ValidationError or schemas.paths.PathError
CaseResolver = Callable[[Mapping[str, Any]], Variant]


def _json_text(value: Any) -> str:
    # json.dumps writes a finite float or an int as its repr: that, without the encoder's
    # setup, for the numbers that are nearly every swept value (NaN stays json's "NaN")
    if type(value) is int or (type(value) is float and math.isfinite(value)):
        return repr(value)
    return json.dumps(value, separators=(',', ':'))


def label_of(assignments: Mapping[str, Any]) -> str | None:
    """A variant's label from its swept values ("pad.stiffness=1e8, ..."), cut to the name limit."""
    text = ", ".join(f"{path}={_json_text(value)}" for path, value in assignments.items())
    if not text:
        return None
    return text if len(text) <= MAX_NAME_LENGTH else text[:MAX_NAME_LENGTH - 3] + "..."


def _block_keys(paths: Sequence[str]) -> dict[str, str]:
    """Per swept path, the key of its block: the path itself for a field of a FIELD_SEPARABLE
    group (unless the sweep also sets that group whole or deeper), "geometry" for GEOMETRY's
    groups, else its group."""
    whole = {p.split(".")[0] for p in paths
             if p.split(".")[0] in FIELD_SEPARABLE and p.count(".") != 1}
    out = {}
    for path in paths:
        group = path.split(".")[0]
        if group in FIELD_SEPARABLE and group not in whole:
            out[path] = path
        else:
            out[path] = "geometry" if group in GEOMETRY else group
    return out


def blocks(paths: Sequence[str]) -> list[tuple[str, ...]]:
    """The swept `paths` in blocks that no check reads across (module docstring), each block's
    paths in sweep order, blocks in the order of their first path."""
    out: dict[str, list[str]] = {}
    for path, key in _block_keys(paths).items():
        out.setdefault(key, []).append(path)
    return [tuple(b) for b in out.values()]


class NotSeparable(RailsweepError):
    """The block-wise expansion cannot vouch for this sweep: expand it case by case (internal:
    never reaches a user)."""


def _fragments(case: Variant, owned: Sequence[str]) -> dict[str, Any]:
    """The model JSON of what a block's case gives its variants, by owner key: a group's JSON,
    a separable field's `"name":value` member, "outputs" and "frequencies" (count, digest)."""
    out: dict[str, Any] = {}
    for key in owned:
        if key == "frequencies":
            out[key] = (case.frequency_count, frequency_digest(case.frequency_hz))
        elif key == "outputs":
            out[key] = case.outputs.model_dump_json()
        elif "." in key:
            group, name = key.split(".")
            out[key] = getattr(case.parameters, group).model_dump_json(include={name})[1:-1]
        else:
            out[key] = getattr(case.parameters, key).model_dump_json() \
                if getattr(case.parameters, key) is not None else "null"
    return out


class SweepVariants(Sequence[Variant]):
    """The variants of a sweep, in product order (the last path fastest), made when indexed.

    Holds the validated cases of each block, their JSON fragments and every variant's content
    hash (made from those fragments, ~10 us a variant); `self[i]` builds variant i (~50 us) from
    its blocks' cases. Use `expand` to make one.
    """

    def __init__(self, sweep: Mapping[str, Sequence[Any]],
                 cases: Sequence[Sequence[Variant]]) -> None:
        self._sweep = {p: list(v) for p, v in sweep.items()}
        self._paths = list(self._sweep)
        self._sizes = [len(v) for v in self._sweep.values()]
        self._length = math.prod(self._sizes)
        block_paths = blocks(self._paths)
        keys = _block_keys(self._paths)
        if len(cases) != len(block_paths) or any(
                len(c) != math.prod(len(self._sweep[p]) for p in b)
                for c, b in zip(cases, block_paths, strict=True)):
            raise ValueError("one validated case per value combination of each block is needed")
        self._cases = [list(c) for c in cases]
        self._reference = cases[0][0]
        position = {p: i for i, p in enumerate(self._paths)}
        self._block_positions = [[position[p] for p in b] for b in block_paths]
        self._block_sizes = [[self._sizes[position[p]] for p in b] for b in block_paths]
        self._owner: dict[str, int] = {}  # group, "outputs", "frequencies" or field -> block
        for b, paths in enumerate(block_paths):
            key = keys[paths[0]]
            for owned in (GEOMETRY if key == "geometry" else (key,)):
                self._owner[owned] = b
        # the JSON of every group and field from its owner's cases, or from the reference
        owned_by = [[k for k, o in self._owner.items() if o == b] for b in range(len(cases))]
        self._json = [[_fragments(case, owned_by[b]) for case in block]
                      for b, block in enumerate(self._cases)]
        self._fields = {g: list(type(getattr(self._reference.parameters, g)).model_fields)
                        for g in FIELD_SEPARABLE}
        unowned = [g for g in (*PARAMETER_GROUPS, "outputs", "frequencies")
                   if g not in self._owner]
        unowned += [f"{g}.{n}" for g in FIELD_SEPARABLE if g not in self._owner
                    for n in self._fields[g]]
        self._reference_json = _fragments(self._reference, unowned)
        for piece in ("{", ",", "}"):
            self._reference_json[piece] = piece
        self._pieces = self._template()
        self.content_hashes: list[str] = [self._hash(choice) for choice in self._all_choices()]

    # ----- Sequence

    def __len__(self) -> int:
        return self._length

    @overload
    def __getitem__(self, index: int) -> Variant: ...

    @overload
    def __getitem__(self, index: slice) -> list[Variant]: ...

    def __getitem__(self, index: int | slice) -> Variant | list[Variant]:
        if isinstance(index, slice):
            return [self._variant(i) for i in range(*index.indices(self._length))]
        i = index + self._length if index < 0 else index
        if not 0 <= i < self._length:
            raise IndexError(f"variant {index} of a sweep of {self._length}")
        return self._variant(i)

    def __iter__(self) -> Iterator[Variant]:
        return (self._variant(i) for i in range(self._length))

    def __eq__(self, other: object) -> bool:
        if isinstance(other, SweepVariants):
            return self._sweep == other._sweep and self.content_hashes == other.content_hashes
        if isinstance(other, Sequence) and not isinstance(other, str | bytes):
            return len(other) == self._length and all(
                a == b for a, b in zip(self, other, strict=True))
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"SweepVariants({self._length} variants of {', '.join(self._paths)})"

    # ----- what planning needs without building variants

    @property
    def work(self) -> int:
        """Total frequencies to solve, summed over the variants."""
        if "frequencies" not in self._owner:
            return self._length * self._reference.frequency_count
        return sum(self.frequency_count(i) for i in range(self._length))

    def frequency_count(self, index: int) -> int:
        """Number of frequencies of variant `index`."""
        if "frequencies" not in self._owner:
            return self._reference.frequency_count
        return self._case(self._choice(index), "frequencies").frequency_count

    def frequency_hz(self, index: int) -> np.ndarray:
        """Frequencies of variant `index`, Hz (the grid's cached array: do not modify)."""
        if "frequencies" not in self._owner:
            return self._reference.frequency_hz
        return self._case(self._choice(index), "frequencies").frequency_hz

    # ----- building

    def _values(self, index: int) -> list[int]:
        """Variant `index`'s position in each path's values (mixed radix, the last fastest)."""
        js = []
        for size in reversed(self._sizes):
            index, j = divmod(index, size)
            js.append(j)
        js.reverse()
        return js

    def _choice(self, index: int) -> list[int]:
        """Per block, the position of variant `index`'s values among that block's cases."""
        js = self._values(index)
        out = []
        for positions, sizes in zip(self._block_positions, self._block_sizes, strict=True):
            k = 0
            for p, size in zip(positions, sizes, strict=True):
                k = k * size + js[p]
            out.append(k)
        return out

    def _all_choices(self) -> list[list[int]]:
        """`_choice` of every variant in order, computed at once (numpy)."""
        js = np.unravel_index(np.arange(self._length), self._sizes)
        per_block = [np.ravel_multi_index([js[p] for p in positions], sizes)
                     for positions, sizes in zip(self._block_positions, self._block_sizes,
                                                 strict=True)]
        return np.stack(per_block, axis=1).tolist()

    def _case(self, choice: list[int], owner: str) -> Variant:
        b = self._owner.get(owner)
        return self._reference if b is None else self._cases[b][choice[b]]

    def _fragment(self, choice: list[int], key: str) -> Any:
        b = self._owner.get(key)
        return self._reference_json[key] if b is None else self._json[b][choice[b]][key]

    def _template(self) -> list[Any]:
        """The parameters' model JSON as pieces: text, or (block, key) of a block's fragment."""
        pieces: list[Any] = []

        def emit(key: str) -> None:
            b = self._owner.get(key)
            piece = self._reference_json[key] if b is None else (b, key)
            if isinstance(piece, str) and pieces and isinstance(pieces[-1], str):
                pieces[-1] += piece
            else:
                pieces.append(piece)

        for n, group in enumerate(PARAMETER_GROUPS):
            pieces.append(("{" if n == 0 else ",") + f'"{group}":')
            if group in FIELD_SEPARABLE and group not in self._owner:
                for m, name in enumerate(self._fields[group]):
                    emit("{" if m == 0 else ",")
                    emit(f"{group}.{name}")
                emit("}")
            else:
                emit(group)
        emit("}")
        return pieces

    def _hash(self, choice: list[int]) -> str:
        json_ = self._json
        text = "".join(p if isinstance(p, str) else json_[p[0]][choice[p[0]]][p[1]]
                       for p in self._pieces)
        count, digest = self._fragment(choice, "frequencies")
        return content_hash_from(text, self._fragment(choice, "outputs"), count, digest)

    def _variant(self, index: int) -> Variant:
        choice = self._choice(index)
        ref = self._reference.parameters
        update: dict[str, Any] = {}
        for group in PARAMETER_GROUPS:
            if group in self._owner:
                update[group] = getattr(self._case(choice, group).parameters, group)
            elif group in FIELD_SEPARABLE:
                fields = {name: getattr(getattr(self._case(choice, f"{group}.{name}").parameters,
                                                group), name)
                          for name in self._fields[group] if f"{group}.{name}" in self._owner}
                if fields:
                    update[group] = getattr(ref, group).model_copy(update=fields)
        assignments = {p: self._sweep[p][j]
                       for p, j in zip(self._paths, self._values(index), strict=True)}
        return self._reference.model_copy(update={
            "index": index, "label": label_of(assignments), "overrides": assignments,
            "parameters": ref.model_copy(update=update) if update else ref,
            "frequencies": self._case(choice, "frequencies").frequencies,
            "outputs": self._case(choice, "outputs").outputs,
            "content_hash": self.content_hashes[index]})


def expand(base: Mapping[str, Any], sweep: Mapping[str, Sequence[Any]],
           set_value: Callable[[dict[str, Any], str, Any], None],
           resolve: CaseResolver, copy_doc: Callable[[Mapping[str, Any]], dict[str, Any]],
           max_work: int) -> SweepVariants:
    """The sweep's variants, validated block by block (module docstring).

    `base` is the study's case document, `set_value(doc, path, value)` sets a swept path in a
    copy made by `copy_doc`, `resolve(doc)` validates one case. NotSeparable when some block
    case does not validate, the work exceeds `max_work` or two variants are the same physics:
    the caller then expands case by case, which names every error.
    """
    paths = list(sweep)
    block_paths = blocks(paths)
    cases: list[list[Variant]] = []
    for block in block_paths:
        made: list[Variant] = []
        for values in itertools.product(*(sweep[p] for p in block)):
            chosen = dict(zip(block, values, strict=True))
            doc = copy_doc(base)
            try:
                for path in paths:  # sweep order, as the case-by-case expansion sets them
                    set_value(doc, path, chosen[path] if path in chosen else sweep[path][0])
                made.append(resolve(doc))
            except Exception as exc:  # any error: the case-by-case expansion reports it
                raise NotSeparable(str(exc)) from None
        cases.append(made)
    variants = SweepVariants(sweep, cases)
    if variants.work > max_work or len(set(variants.content_hashes)) != len(variants):
        raise NotSeparable("too much work, or repeated physics")
    return variants


# ----- a study's variants, a list or a SweepVariants, read without building every variant

def content_hashes(variants: Sequence[Variant]) -> list[str]:
    """Every variant's content hash, in order."""
    if isinstance(variants, SweepVariants):
        return list(variants.content_hashes)
    return [v.content_hash for v in variants]


def content_hash_at(variants: Sequence[Variant], index: int) -> str:
    """Variant `index`'s content hash."""
    if isinstance(variants, SweepVariants):
        return variants.content_hashes[index]
    return variants[index].content_hash


def frequency_arrays(variants: Sequence[Variant]) -> list[np.ndarray]:
    """Every variant's frequencies (Hz), in order."""
    if isinstance(variants, SweepVariants):
        return [variants.frequency_hz(i) for i in range(len(variants))]
    return [v.frequency_hz for v in variants]


def frequency_count_at(variants: Sequence[Variant], index: int) -> int:
    """Variant `index`'s number of frequencies."""
    if isinstance(variants, SweepVariants):
        return variants.frequency_count(index)
    return variants[index].frequency_count


def frequency_hz_at(variants: Sequence[Variant], index: int) -> np.ndarray:
    """Variant `index`'s frequencies, Hz."""
    if isinstance(variants, SweepVariants):
        return variants.frequency_hz(index)
    return variants[index].frequency_hz


def snapshot(variants: Sequence[Variant]) -> Sequence[Variant]:
    """`variants` as they are now, for use outside a lock: a SweepVariants (which never
    changes) as it is, a list copied."""
    return variants if isinstance(variants, SweepVariants) else list(variants)
