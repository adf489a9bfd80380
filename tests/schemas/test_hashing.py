"""Content hashes: the same physics gives the same hash; any change of physics another one."""

from __future__ import annotations

import copy
import json
import random
from typing import Any

import pytest
from pydantic import ValidationError

from core import params as core
from schemas.study import StudyRequest, Variant
from tests.schemas.conftest import FIG3


def _hashes(doc: dict[str, Any]) -> list[str]:
    return [v.content_hash for v in StudyRequest.model_validate(doc).resolve()]


def _shuffled(doc: Any, rng: random.Random) -> Any:
    if isinstance(doc, dict):
        items = list(doc.items())
        rng.shuffle(items)
        return {k: _shuffled(v, rng) for k, v in items}
    return doc


def test_hash_is_a_sha256_hex_digest(fig3: dict[str, Any]) -> None:
    for h in _hashes(fig3):
        assert len(h) == 64 and int(h, 16) >= 0


def test_hash_does_not_depend_on_key_order(fig3: dict[str, Any]) -> None:
    rng = random.Random(3)
    assert all(_hashes(_shuffled(fig3, rng)) == _hashes(fig3) for _ in range(5))


def test_hash_does_not_depend_on_defaults_being_written_out(fig3: dict[str, Any]) -> None:
    written = StudyRequest.model_validate(fig3).model_dump(mode="json")
    assert written["rail"]["youngs_modulus"] == core.Rail.youngs_modulus  # really written out
    assert _hashes(json.loads(json.dumps(written))) == _hashes(fig3)


@pytest.mark.parametrize(("a", "b"), [
    ({"excitation": {"position": "midspan"}}, {"excitation": {"z": 0.3}}),
    ({"excitation": {"position": "sleeper"}}, {"excitation": {"z": -0.0}}),
    ({"absorber": {}}, {"absorber": {"k3": 1.8e6 / 4, "stations": 8}}),
    ({"absorber": {"bottom": {"width": 0.02, "height": 0.05}}},
     {"absorber": {"bottom": {
         "bending_stiffness": core.Bar.from_section(0.02, 0.05).bending_stiffness,
         "mass_per_length": core.Bar.from_section(0.02, 0.05).mass_per_length}}}),
    ({"frequencies": {"start": 100, "stop": 300, "count": 3}},
     {"frequencies": {"values": [100, 200, 300]}}),
    ({"rail": {"density": 7850}}, {"rail": {"density": 7850.0}}),
    ({"name": "one"}, {"name": "two"}),
])
def test_equivalent_documents_have_equal_hashes(a: dict[str, Any], b: dict[str, Any]) -> None:
    base = {"frequencies": {"values": [100.0, 200.0]}}
    assert _hashes({**base, **a}) == _hashes({**base, **b})


@pytest.mark.parametrize("change", [
    {"rail": {"density": 7851}}, {"pad": {"stiffness": 3.5e8 * (1 + 1e-15)}},
    {"sleeper": {"mass": 160}}, {"ballast": {"loss_factor": 0.9}},
    {"track": {"sleepers_each_side": 99}}, {"track": {"sleeper_spacing": 0.65}},
    {"absorber": None}, {"absorber": {"model": "rigid"}}, {"absorber": {"k1": 4e7}},
    {"absorber": {"centres": [0.0]}}, {"absorber": {"upper": {"bending_stiffness": 2e3,
                                                              "mass_per_length": 6.0}}},
    {"excitation": {"z": 0.31}}, {"frequencies": {"values": [100.0, 201.0]}},
    {"outputs": {"transfer_z": [0.6]}}, {"outputs": {"forces": True}},
])
def test_any_change_of_physics_changes_the_hash(change: dict[str, Any]) -> None:
    base = {"absorber": {}, "frequencies": {"values": [100.0, 200.0]}}
    assert _hashes({**base, **change}) != _hashes(base)


def test_variant_round_trip_keeps_and_checks_its_hash(fig3: dict[str, Any]) -> None:
    variant = StudyRequest.model_validate(fig3).resolve()[2]
    doc = json.loads(variant.model_dump_json())
    again = Variant.model_validate(doc)
    assert again == variant and again.content_hash == variant.content_hash
    without = {k: v for k, v in doc.items() if k != "content_hash"}
    assert Variant.model_validate(without).content_hash == variant.content_hash
    tampered = copy.deepcopy(doc)
    tampered["parameters"]["absorber"]["k1"] = 40e6
    with pytest.raises(ValidationError) as info:
        Variant.model_validate(tampered)
    assert [tuple(e["loc"]) for e in info.value.errors()] == [("content_hash",)]


def test_hash_is_independent_of_the_variant_position() -> None:
    doc = copy.deepcopy(FIG3)
    doc["sweep"] = {"absorber.length": [2.4, 1.2, 0.6]}
    assert _hashes(doc) == list(reversed(_hashes(FIG3)))
