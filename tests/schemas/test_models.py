"""Every model: round trip through Python and JSON, and its dump valid against its JSON Schema."""

from __future__ import annotations

import io
import json
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from pydantic import BaseModel

from schemas import export
from schemas.frequencies import FrequencyList, FrequencyRange, ThirdOctaveBands
from schemas.outputs import OutputOptions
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
)
from schemas.results import (
    AbsorberModesResult,
    ComplexSeries,
    Energy,
    ResultsDocument,
    RigidBending,
    RigidBendingSplit,
    StudyInfo,
    TransferReceptance,
    VariantResult,
    build_results_document,
)
from schemas.study import StudyRequest
from schemas.variant import ResolvedAbsorber, ResolvedExcitation, ResolvedParameters, Variant
from tests.schemas.conftest import FIG3, SMALL


def _instances() -> list[BaseModel]:
    request = StudyRequest.model_validate(FIG3)
    variant = request.resolve()[1]
    section = dict(SMALL, absorber={"upper": {"width": 0.02, "height": 0.03, "sides": 1}},
                   variants=[{"name": "bare", "absorber": None}, {"frequencies":
                                                                 {"third_octave": [100, 200]}}])
    results = ResultsDocument.model_validate(build_results_document(request, {}))
    split = RigidBendingSplit(rigid=[1.0, None], bending=[0.5, 2.0])
    return [
        RailParams(), PadParams(), SleeperParams(), BallastParams(), TrackParams(),
        BarProperties(bending_stiffness=1e4, mass_per_length=10.0),
        BarSection(width=0.02, height=0.05), AbsorberParams(), ExcitationZ(z=-0.3),
        ExcitationPosition(position="sleeper"), FrequencyList(values=[10.0, 20.0]),
        FrequencyRange(start=1, stop=2, count=3, spacing="log"),
        ThirdOctaveBands(third_octave=[50, 5000]), OutputOptions(transfer_z=[0.0, -1.2]),
        request, StudyRequest.model_validate(section), variant, variant.parameters,
        variant.parameters.absorber, ResolvedExcitation(z=0.1),  # type: ignore[list-item]
        ComplexSeries(re=[1.0, None], im=[0.0, None]),
        TransferReceptance(z=0.6, re=[1.0], im=[-1.0]),
        Energy(rail=[1.0], bottom_bar=None, upper_bar=[2.0]),
        RigidBending(bottom_bar=split, upper_bar=split),
        AbsorberModesResult(frequency_hz=[247.0], bar=["bottom"], kind=["translation"],
                            rigid=[True]),
        results, results.study, results.variants[0],
    ]


INSTANCES = _instances()
IDS = [type(m).__name__ for m in INSTANCES]


@pytest.mark.parametrize("model", INSTANCES, ids=IDS)
def test_python_round_trip(model: BaseModel) -> None:
    assert type(model).model_validate(model.model_dump()) == model


@pytest.mark.parametrize("model", INSTANCES, ids=IDS)
def test_json_round_trip(model: BaseModel) -> None:
    assert type(model).model_validate_json(model.model_dump_json()) == model


@pytest.mark.parametrize("model", INSTANCES, ids=IDS)
def test_dump_is_valid_against_the_exported_json_schema(model: BaseModel) -> None:
    schema = export.json_schema(type(model), mode="serialization")
    assert schema["type"] == "object"
    jsonschema.Draft202012Validator(schema).validate(json.loads(model.model_dump_json()))


def test_every_model_has_an_object_schema() -> None:
    classes = {type(m) for m in INSTANCES} | set(export.DOCUMENT_MODELS.values())
    assert {StudyRequest, Variant, ResolvedParameters, ResolvedAbsorber, VariantResult,
            ResultsDocument, StudyInfo} <= classes
    for cls in classes:
        for mode in ("validation", "serialization"):
            schema = export.json_schema(cls, mode=mode)  # type: ignore[arg-type]
            jsonschema.Draft202012Validator.check_schema(schema)
            assert schema["type"] == "object" and schema["$schema"] == export.SCHEMA_DIALECT


def test_the_request_schema_accepts_the_fig3_document_and_refuses_unknown_fields() -> None:
    validator = jsonschema.Draft202012Validator(export.json_schema(StudyRequest))
    validator.validate(FIG3)
    assert not validator.is_valid({**FIG3, "colour": "red"})
    assert not validator.is_valid({**FIG3, "rail": {"density": -1}})


def test_schema_bytes_register_as_an_mcap_jsonschema_channel() -> None:
    request = StudyRequest.model_validate(FIG3)
    doc = build_results_document(request, {}, study_id="00112233")
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start()
    schema_id = writer.register_schema(name="railsweep.ResultsDocument", encoding="jsonschema",
                                       data=export.json_schema_bytes(ResultsDocument))
    channel = writer.register_channel(topic="/results", message_encoding="json",
                                      schema_id=schema_id)
    writer.add_message(channel, log_time=1, publish_time=1,
                       data=json.dumps(doc, allow_nan=False).encode())
    writer.finish()
    buf.seek(0)
    messages: list[tuple[Any, Any]] = [(s, m) for s, _, m in make_reader(buf).iter_messages()]
    (schema, message), = messages
    assert schema.encoding == "jsonschema"
    parsed = json.loads(schema.data)
    assert parsed["type"] == "object"
    body = json.loads(message.data)
    jsonschema.Draft202012Validator(parsed).validate(body)
    assert ResultsDocument.model_validate(body).model_dump(mode="json") == doc
