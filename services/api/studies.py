"""Studies resource: submit, list, get, cancel, results, live events, archive and plots."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import AsyncIterator, Callable, Coroutine, Iterator
from functools import partial
from pathlib import Path
from typing import Annotated, Any, Literal

import anyio
import anyio.to_thread
from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from fastapi.routing import APIRoute
from fastapi.sse import EventSourceResponse, ServerSentEvent
from pydantic import ValidationError

from core.errors import InputError
from schemas.status import FINAL_STATES, StudyState, StudyStatus
from schemas.study import StudyRequest
from services.api.deps import CoordinatorDep, StudyId, get_coordinator, get_settings
from services.api.models import Page
from services.api.parquet import MEDIA_TYPE as PARQUET_MEDIA_TYPE
from services.api.problems import NOT_FOUND_RESPONSE, is_json, problem
from services.api.results import results_response
from services.coordinator.engine import Coordinator
from services.coordinator.errors import IdempotencyConflict, StudyLimitExceeded
from services.coordinator.study import now_utc
from services.design.plots import DESIGN_PLOTS, PlotUnavailable, design_plot
from services.results.plots import QUANTITIES, plot_quantity
from services.results.series import QuantityUnavailable

log = logging.getLogger(__name__)

router = APIRouter(prefix="/studies", tags=["studies"])

MCAP_MEDIA_TYPE = "application/x-mcap"
REPLAYED_HEADER = "Idempotent-Replayed"  # "true" when a submission returned an existing study
# How long one blocking coord.events call may wait (s); bounds a worker thread per open stream.
EVENTS_WAIT_S = 5.0
# Threads the open event streams may hold at once, apart from anyio's default pool (40), so
# that open streams never starve /healthz or the other endpoints; further streams queue.
EVENTS_THREADS = 256


# Threads that parse, validate and plan submissions at once. Submitting is pure Python (the GIL
# runs one at a time anyway); each further thread only lengthens the event loop's waits for the
# interpreter: with three 10^4-variant POSTs on three threads /healthz waited up to 137 ms.
SUBMIT_THREADS = 1


def _app_limiter(request: Request, name: str, tokens: int) -> anyio.CapacityLimiter:
    """The app's own CapacityLimiter `name` (made on first use, in the loop)."""
    limiter: anyio.CapacityLimiter | None = getattr(request.app.state, name, None)
    if limiter is None:
        limiter = anyio.CapacityLimiter(tokens)
        setattr(request.app.state, name, limiter)
    return limiter


def events_limiter(request: Request) -> anyio.CapacityLimiter:
    """The app's CapacityLimiter for event-stream waits."""
    return _app_limiter(request, "events_limiter", EVENTS_THREADS)


def submit_limiter(request: Request) -> anyio.CapacityLimiter:
    """The app's CapacityLimiter for submissions (SUBMIT_THREADS)."""
    return _app_limiter(request, "submit_limiter", SUBMIT_THREADS)


def existing_study(study_id: StudyId, coord: CoordinatorDep) -> str:
    """The id of a study the coordinator knows, else 404 (checked before a stream starts)."""
    coord.get(study_id)
    return study_id


ExistingStudy = Annotated[str, Depends(existing_study)]


def _idempotency_key(raw: str | None) -> str | None:
    # The IETF draft sends the key as a structured-field string ("..."); accept a bare token too.
    if raw is None:
        return None
    key = raw.strip()
    if len(key) >= 2 and key[0] == key[-1] == '"':
        key = key[1:-1]
    return key or None


IDEMPOTENCY_KEY_MAX = 255


def _validated(body: bytes, content_type: str | None, max_work: int) -> StudyRequest:
    """The study document in `body`, validated (and resolved) as FastAPI would, under this
    server's work cap `max_work` (settings.max_work: a sweep over it fails before its variants
    are built); on a worker thread, since a large sweep takes seconds. RequestValidationError
    with ("body", ...) paths, 400 for a body that cannot be decoded."""
    if not body:
        raise RequestValidationError([{"type": "missing", "loc": ("body",),
                                       "msg": "Field required", "input": None}])
    doc: Any = body
    if is_json(content_type):  # else 415 (problems._validation), as for FastAPI's own bodies
        try:
            doc = json.loads(body)
        except json.JSONDecodeError as exc:
            raise RequestValidationError([{"type": "json_invalid", "loc": ("body", exc.pos),
                                           "msg": "JSON decode error", "input": {},
                                           "ctx": {"error": exc.msg}}],
                                         body=exc.doc) from None  # for its line and column
        except (ValueError, RecursionError) as exc:  # not UTF-8/16/32, or nested too deep
            raise HTTPException(400, "There was an error parsing the body") from exc
    try:
        return StudyRequest.model_validate(doc, context={"max_work": max_work})
    except ValidationError as exc:
        raise RequestValidationError(
            [{**err, "loc": ("body", *err.get("loc", ()))} for err in exc.errors()]) from None


class OffLoopSubmitRoute(APIRoute):
    """POST /studies with parsing, validation, planning and the archive's creation on a worker
    thread: FastAPI validates bodies on the event loop, where a 100 x 100 sweep stalled every
    other request (/healthz included) for seconds. The endpoint's signature still documents the
    body, header and responses in OpenAPI."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        async def handler(http_request: Request) -> Response:
            coord = get_coordinator(http_request)
            max_work = get_settings(http_request).max_work
            key = http_request.headers.get("idempotency-key")
            if key is not None and len(key) > IDEMPOTENCY_KEY_MAX:
                raise RequestValidationError([{
                    "type": "string_too_long", "loc": ("header", "idempotency-key"),
                    "msg": f"String should have at most {IDEMPOTENCY_KEY_MAX} characters",
                    "input": key[:80], "ctx": {"max_length": IDEMPOTENCY_KEY_MAX}}])
            body = await http_request.body()
            response = Response()

            def work() -> StudyStatus:
                request = _validated(body, http_request.headers.get("content-type"), max_work)
                return submit_study(request, response, coord, key)

            status = await anyio.to_thread.run_sync(work, limiter=submit_limiter(http_request))
            # Location, and Idempotent-Replayed for a study this key already created
            return JSONResponse(status.model_dump(mode="json", by_alias=True), status_code=202,
                                headers={k: v for k, v in response.headers.items()
                                         if k in ("location", REPLAYED_HEADER.lower())})

        return handler


def submit_study(
    request: StudyRequest,
    response: Response,
    coord: CoordinatorDep,
    idempotency_key: Annotated[
        str | None,
        Header(
            max_length=255,
            description="retrying with the same key and body returns the same study; "
            "the same key with another body is refused (409)",
        ),
    ] = None,
) -> StudyStatus:
    """Queue a study; answers 202 with its status and a Location to poll.

    A retry with the same Idempotency-Key and document returns the study already created, marked
    by the header ``Idempotent-Replayed: true``.
    """
    asked = now_utc()
    try:
        status = coord.submit(request, idempotency_key=_idempotency_key(idempotency_key))
    except (IdempotencyConflict, StudyLimitExceeded):
        raise  # their own problem types (409, 422)
    except ValidationError as exc:
        # Raised when variants are resolved (e.g. a sweep value out of bounds): same 422 shape.
        raise RequestValidationError(
            [{**err, "loc": ("body", *err.get("loc", ()))} for err in exc.errors()]
        ) from exc
    except InputError as exc:
        # core's parameter checks name the parameter in the message (e.g. absorber.centres).
        raise RequestValidationError(
            [{"type": "value_error", "loc": ("body",), "msg": str(exc)}]
        ) from exc
    response.headers["Location"] = f"/v1/studies/{status.id}"
    if status.created < asked:  # a new study is created after the request came: this one was not
        response.headers[REPLAYED_HEADER] = "true"
        log.info("study %s exists for this Idempotency-Key: returned as it is", status.id)
        return status
    log.info("study %s submitted (%d chunks)", status.id, status.chunks_total)
    return status


router.add_api_route(
    "", submit_study, methods=["POST"], status_code=202, response_model=StudyStatus,
    responses={409: problem("Idempotency-Key reused with a different body"),
               503: problem("The coordinator is not running")},
    route_class_override=OffLoopSubmitRoute,
)


@router.get("", response_model=Page[StudyStatus])
def list_studies(
    coord: CoordinatorDep,
    status: StudyState | None = None,
    tag: Annotated[str | None, Query(max_length=200)] = None,
    offset: Annotated[int, Query(ge=0, le=1_000_000_000)] = 0,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
) -> Page[StudyStatus]:
    """Studies, oldest first (submission order), optionally filtered by status and tag."""
    items, count = coord.list(status=status, tag=tag, offset=offset, limit=limit)
    return Page[StudyStatus](data=items, count=count)


@router.get("/{study_id}", response_model=StudyStatus, responses=NOT_FOUND_RESPONSE)
def get_study(study_id: StudyId, coord: CoordinatorDep) -> StudyStatus:
    """Status, progress (chunks done of total), ETA and error of one study."""
    return coord.get(study_id)


@router.delete("/{study_id}", response_model=StudyStatus, responses=NOT_FOUND_RESPONSE)
def cancel_study(study_id: StudyId, coord: CoordinatorDep) -> StudyStatus:
    """Cancel a study: outstanding chunks are dropped; a finished study is left as it is."""
    status = coord.cancel(study_id)
    log.info("study %s cancel requested: now %s", study_id, status.status)
    return status


@router.get(
    "/{study_id}/results",
    responses={**NOT_FOUND_RESPONSE,
               200: {"content": {"application/json": {}, "text/csv": {},
                                 PARQUET_MEDIA_TYPE: {}},
                     "description": "the results document (partial while running)"}},
)
def get_results(
    study_id: StudyId,
    coord: CoordinatorDep,
    format: Literal["json", "csv", "parquet"] = "json",
    variants: Annotated[
        Literal["all", "computed"] | None,
        Query(description="all: every variant, null where not computed; computed: only the "
                          "variants with at least one computed frequency (each keeps its "
                          "`index`). Default: computed for a cancelled or failed study, else "
                          "all"),
    ] = None,
) -> Response:
    """The results document as JSON, or ``?format=csv`` for one row per variant and frequency,
    or ``?format=parquet`` for that table as Parquet (typed columns, units in the metadata).

    A cancelled or failed study leaves out, by default, the variants it never computed (instead
    of their full-length lists of nulls); ``?variants=all`` returns them.
    """
    status = coord.get(study_id).status
    computed = (variants or ("computed" if status in ("cancelled", "failed") else "all")) \
        == "computed"
    return results_response(coord.results_stream(study_id, computed_only=computed), format,
                            computed)


async def _event_stream(
    coord: Coordinator, study_id: str, after: int, limiter: anyio.CapacityLimiter
) -> AsyncIterator[ServerSentEvent]:
    """Every event with id > ``after``, in order, until the study is final.

    The blocking waits run on `limiter`'s threads, not on the default pool.
    """
    draining = False
    while True:
        wait = 0.0 if draining else EVENTS_WAIT_S
        started = time.monotonic()
        batch = await anyio.to_thread.run_sync(
            partial(coord.encoded_events, study_id, after=after, timeout=wait),
            abandon_on_cancel=True, limiter=limiter,
        )
        for event_id, kind, text in batch:  # texts encoded once, shared by every stream
            yield ServerSentEvent(id=str(event_id), event=kind, raw_data=text)
            after = event_id
        if batch:
            continue
        if draining:
            return
        status = await anyio.to_thread.run_sync(coord.get, study_id, limiter=limiter)
        # Final: one more non-blocking read picks up events written just before the state flip.
        draining = status.status in FINAL_STATES
        if not draining and time.monotonic() - started < wait / 2:
            # Nothing new, not final, yet no wait: the coordinator is stopping. End the stream;
            # the client resumes with Last-Event-ID.
            log.info("event stream of %s ends early: coordinator not waiting", study_id)
            return


@router.get(
    "/{study_id}/events",
    response_class=EventSourceResponse,
    responses={**NOT_FOUND_RESPONSE,
               503: problem("Too many open event streams (Retry-After says when to retry)")},
)
async def stream_events(
    study_id: ExistingStudy,
    coord: CoordinatorDep,
    request: Request,
    last_event_id: Annotated[
        int | None,
        Header(ge=0, le=2**53, description="resume after this event id (sent back by EventSource)"),
    ] = None,
) -> AsyncIterator[ServerSentEvent]:
    """Server-Sent Events: progress, each chunk's results and status changes, with ``id:`` fields.

    The stream ends after the study reaches a final state; reconnecting with ``Last-Event-ID``
    resumes after that event without loss or duplication.
    """
    async for event in _event_stream(coord, study_id, last_event_id or 0, events_limiter(request)):
        yield event


def _read_prefix(path: Path, size: int, chunk: int = 1 << 16) -> Iterator[bytes]:
    # The archive may still grow: send exactly the bytes present when the request came.
    with path.open("rb") as f:
        remaining = size
        while remaining > 0:
            data = f.read(min(chunk, remaining))
            if not data:
                return
            remaining -= len(data)
            yield data


@router.get(
    "/{study_id}/archive",
    response_class=FileResponse,
    responses={**NOT_FOUND_RESPONSE,
               200: {"content": {MCAP_MEDIA_TYPE: {}},
                     "description": "the study's MCAP file (unfinished while running)"}},
)
def download_archive(study_id: StudyId, coord: CoordinatorDep) -> Response:
    """The study's MCAP archive; while running, the part written so far."""
    status = coord.get(study_id)
    path = coord.archive_path(study_id)
    filename = f"{study_id}.mcap"
    if not path.is_file():
        raise HTTPException(404, f"study {study_id} has no archive yet")
    if status.status in FINAL_STATES:
        return FileResponse(path, media_type=MCAP_MEDIA_TYPE, filename=filename)
    size = path.stat().st_size
    return StreamingResponse(
        _read_prefix(path, size), media_type=MCAP_MEDIA_TYPE,
        headers={"Content-Length": str(size),
                 "Content-Disposition": f'attachment; filename="{filename}"'},
    )


@router.get(
    "/{study_id}/plots/{quantity}.png",
    response_class=Response,
    responses={**NOT_FOUND_RESPONSE,
               200: {"content": {"image/png": {}},
                     "description": "a standard plot of the results so far (PNG)"}},
)
def get_plot(study_id: StudyId, quantity: str, coord: CoordinatorDep) -> Response:
    """One standard plot (receptance, transfer_receptance, decay_rate, decay_rate_bands, energy,
    rigid_bending, noise_reduction) of every variant, or of a design study (history, pareto,
    params, best_bands, calibration), as PNG; 404 if the study lacks its data."""
    if quantity not in QUANTITIES and quantity not in DESIGN_PLOTS:
        raise HTTPException(404, f"unknown plot {quantity!r}; choose one of "
                                 f"{', '.join([*QUANTITIES, *DESIGN_PLOTS])}")
    if coord.get(study_id).chunks_done == 0:
        raise HTTPException(404, f"study {study_id} has no results to plot yet")
    document = coord.results(study_id)
    try:
        png = (design_plot(document, quantity) if quantity in DESIGN_PLOTS
               else plot_quantity(document, quantity))
    except (QuantityUnavailable, PlotUnavailable) as exc:
        raise HTTPException(404, str(exc)) from exc
    return Response(png, media_type="image/png")
