"""Reliability round 3 (issue 25): what the third adversarial run broke, each kept fixed.

Real zenoh on loopback (ephemeral ports), real worker threads or processes, real MCAP archives,
real uvicorn over HTTP. Each test failed on the code before its fix.
"""

from __future__ import annotations

import json
import sys
import typing
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from schemas.design import OptimizeSpec
from schemas.study import StudyRequest
from services.archive.reader import archive_path
from services.coordinator.engine import Coordinator
from services.design.local import solve_variant
from services.design.loop import DesignLoop
from services.settings import Settings
from tests.design.conftest import case
from tests.support.api import free_port
from tests.support.workers import worker_threads

pytestmark = pytest.mark.timeout(180)

REPO = Path(__file__).resolve().parents[1]


def settings_for(archive: Path, **overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "listen": [f"tcp/127.0.0.1:{free_port()}"], "connect": [],
        "namespace": f"t{uuid.uuid4().hex[:12]}", "workers": 0, "chunk_size": 8,
        "archive": archive, "lease_seconds": 60.0, "max_retries": 2}
    values.update(overrides)
    return Settings(**values)


def optimize_doc(sampler: str, trials: int = 4, batch: int = 2) -> dict[str, Any]:
    """A one-objective optimisation (two parameters) on a short track, three bands."""
    return {**case(500, 630, absorber={}), "optimize": {
        "parameters": {"absorber.k1": {"low": 1.5e7, "high": 1.6e8, "log": True},
                       "absorber.bottom.mass_per_length": {"low": 4.0, "high": 30.0}},
        "objectives": [{"maximize": "decay_rate_en15461_band_mean"}],
        "trials": trials, "batch": batch, "seed": 3, "sampler": sampler}}


def lose_cmaes(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make this process a deployment without the `cmaes` package: `import cmaes` fails, and
    Optuna's CMA-ES sampler fails where it first needs it (its lazy import may have loaded the
    module already in this process)."""
    import optuna

    def missing(self: Any, study: Any, trial: Any, search_space: dict[str, Any]) -> Any:
        if not search_space:  # before its first complete trial it samples nothing itself
            return {}
        raise ModuleNotFoundError("No module named 'cmaes'", name="cmaes")

    for name in [m for m in sys.modules if m == "cmaes" or m.startswith("cmaes.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "cmaes", None)
    monkeypatch.setattr(optuna.samplers.CmaEsSampler, "sample_relative", missing)


@pytest.fixture
def without_cmaes(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    lose_cmaes(monkeypatch)
    yield


# --------------------------------------------------------------------------- 1: optional options


def samplers() -> tuple[str, ...]:
    """Every value of `optimize.sampler` a document may name (read from the model)."""
    return typing.get_args(OptimizeSpec.model_fields["sampler"].annotation)


def test_the_sampler_option_is_a_closed_list_read_from_the_model() -> None:
    assert set(samplers()) >= {"auto", "tpe", "cmaes", "nsga2"}


def test_every_package_a_sampler_needs_is_a_dependency_pinned_in_the_lock() -> None:
    from schemas.design import SAMPLER_PACKAGES

    repo = Path(__file__).resolve().parents[1]
    lock = (repo / "requirements" / "lock.txt").read_text().splitlines()
    pyproject = (repo / "pyproject.toml").read_text()
    needed = {p for packages in SAMPLER_PACKAGES.values() for p in packages}
    assert needed, "no sampler needs a package: the check below proves nothing"
    assert set(SAMPLER_PACKAGES) <= set(samplers())
    for package in needed:
        assert any(line.startswith(f"{package}==") for line in lock), package
        assert f'"{package}>=' in pyproject, package


@pytest.mark.parametrize("sampler", ["auto", "tpe", "cmaes", "nsga2"])
def test_every_sampler_a_document_can_name_runs_with_the_locked_packages(sampler: str) -> None:
    # enough trials that each sampler passes its startup (random) trials and samples for real
    request = StudyRequest.model_validate(optimize_doc(sampler, trials=6, batch=2))
    loop = DesignLoop(request)
    while not loop.done:
        for v in loop.pending():
            loop.solved(v, solve_variant(v))
    assert [r.state for r in loop.records] == ["complete"] * 6


def test_a_sampler_whose_package_is_missing_is_refused_with_the_field_path(
        without_cmaes: None) -> None:
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(optimize_doc("cmaes"))
    errors = info.value.errors()
    assert [e["loc"] for e in errors] == [("optimize", "sampler")], errors
    assert "cmaes" in errors[0]["msg"] and "install" in errors[0]["msg"], errors[0]["msg"]
    # the others are still accepted
    StudyRequest.model_validate(optimize_doc("tpe"))


def test_a_design_loop_that_raises_fails_its_study_with_the_reason(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Whatever breaks in a design study's loop (here its sampler's package vanishing after
    validation) ends the study `failed` with the reason, not `running` for ever."""
    request = StudyRequest.model_validate(optimize_doc("cmaes", trials=8, batch=2))
    settings = settings_for(tmp_path / "archive")
    with Coordinator(settings) as coord, worker_threads(settings, 1):
        lose_cmaes(monkeypatch)
        try:
            status = coord.wait(coord.submit(request).id, timeout=60)
        finally:
            coord.drain()
    assert status.status == "failed", status
    assert status.error is not None and "cmaes" in status.error, status.error


def _unfinished_design_archive(settings: Settings, trials_before_stop: int) -> str:
    """A cmaes optimisation stopped (coordinator stopped, archive left open) after some trials."""
    request = StudyRequest.model_validate(optimize_doc("cmaes", trials=40, batch=1))
    with Coordinator(settings) as coord, worker_threads(settings, 1):
        try:
            study_id = coord.submit(request).id
            assert coord.wait_for(lambda c: sum(
                e.kind == "trial" for e in c.events(study_id, 0, timeout=0))
                >= trials_before_stop, timeout=120)
        finally:
            coord.drain()
    return study_id


def _unfinished_plain_archive(settings: Settings) -> str:
    request = StudyRequest.model_validate({
        "name": "plain", "track": {"sleepers_each_side": 20},
        "frequencies": {"start": 50, "stop": 3000, "count": 24, "spacing": "log"}})
    with Coordinator(settings) as coord:  # no workers: nothing done, archive left open
        return coord.submit(request).id


def test_restore_isolates_each_archive_and_reports_the_ones_it_cannot_restore(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    archive = tmp_path / "archive"
    settings = settings_for(archive)
    design_id = _unfinished_design_archive(settings, trials_before_stop=4)
    plain_id = _unfinished_plain_archive(settings)
    foreign_id, truncated_id = uuid.uuid4().hex, uuid.uuid4().hex
    archive_path(archive, foreign_id).write_bytes(b"PK\x03\x04 a zip file, not an archive" * 9)
    good = archive_path(archive, plain_id).read_bytes()
    archive_path(archive, truncated_id).write_bytes(good[:7])  # cut inside the magic
    (archive / "notes.txt").write_text("not a study")  # other files are ignored

    lose_cmaes(monkeypatch)  # this deployment lost the package
    with Coordinator(settings_for(archive)) as coord:
        plain = coord.get(plain_id)
        assert plain.status == "queued" and plain.chunks_total > 0, plain  # resumed
        broken = {s: coord.get(s) for s in (design_id, foreign_id, truncated_id)}
        listed, total = coord.list()
    for study_id, status in broken.items():
        assert status.status == "failed", (study_id, status)
        assert status.error is not None and "not restored" in status.error, status.error
    assert "cmaes" in broken[design_id].error  # type: ignore[operator]
    assert total == 4 and {s.id for s in listed} == {plain_id, design_id, foreign_id,
                                                      truncated_id}
    # nothing was rewritten: with the package back, the design study resumes where it was
    monkeypatch.undo()
    with Coordinator(settings_for(archive)) as coord:
        assert coord.get(design_id).status in ("queued", "running")


# --------------------------------------------------------------------------- 2: meaningless values


def calibrate_doc(db_per_m: list[float], **track: Any) -> dict[str, Any]:
    doc = json.loads((REPO / "examples" / "calibrate-pads.json").read_text())
    doc["calibrate"]["measured"]["decay_rate_en15461"]["db_per_m"][:len(db_per_m)] = db_per_m
    doc["track"] = {**doc.get("track", {}), **track}
    return doc


def _errors(doc: dict[str, Any]) -> list[dict[str, Any]]:
    with pytest.raises(ValidationError) as info:
        StudyRequest.model_validate(doc)
    return info.value.errors()


MEASURED = ("calibrate", "measured", "decay_rate_en15461", "db_per_m")


def test_a_measured_decay_rate_no_track_can_show_is_refused_with_its_field_path() -> None:
    # the reproducer: 1e308 dB/m finished `done`, then every results call answered 500
    errors = _errors(calibrate_doc([1e308]))
    assert [e["loc"] for e in errors] == [MEASURED], errors
    assert "db_per_m[0]" in errors[0]["msg"] and "at most" in errors[0]["msg"]


def test_the_decay_rate_bound_is_the_load_points_own_term_at_the_studys_spacing() -> None:
    # EN 15461: DR = 4.343 / sum |U_n/U_0|^2 dx_n <= 4.343 / dx_0, dx_0 = D / 8 (positions 0,
    # D/4, ...): for D = 0.6 m, 57.9 dB/m. Just under passes, just over is refused at its index.
    bound = 4.343 / (0.6 / 8)
    StudyRequest.model_validate(calibrate_doc([0.999 * bound], sleeper_spacing=0.6))
    errors = _errors(calibrate_doc([5.0, 1.001 * bound], sleeper_spacing=0.6))
    assert [e["loc"] for e in errors] == [(*MEASURED, 1)], errors
    assert "0.6 m" in errors[0]["msg"]


def test_the_bound_is_the_numerical_maximum_of_the_en15461_decay_rate() -> None:
    """Independent check of the bound: a response that vanishes beyond the load point (the
    steepest possible decay) gives exactly 4.343 / dx_0 with core.metrics."""
    import numpy as np

    from core.metrics import EN15461_POSITIONS_BAYS, decay_rate_en15461
    from schemas.design import EN15461_MAX_DB_PER_M_TIMES_SPACING

    spacing = 0.6
    x = EN15461_POSITIONS_BAYS * spacing
    u = np.zeros((1, x.size), complex)
    u[0, 0] = 1.0
    steepest = float(decay_rate_en15461(u + 1e-300, x)[0])
    assert steepest == pytest.approx(EN15461_MAX_DB_PER_M_TIMES_SPACING / spacing, rel=1e-12)


def test_every_json_document_the_api_serves_writes_non_finite_numbers_as_null() -> None:
    import numpy as np

    from schemas.json_numbers import finite_json
    from services.api.responses import FiniteJSONResponse

    document = {"a": float("nan"), "b": [1.0, float("inf"), -float("inf")],
                "c": {"d": np.float64("nan"), "e": np.array([1.5, np.inf])}, "f": (2, "NaN")}
    body = FiniteJSONResponse(document).body
    assert json.loads(body) == {"a": None, "b": [1.0, None, None],
                                "c": {"d": None, "e": [1.5, None]}, "f": [2, "NaN"]}
    assert b"NaN" not in body.replace(b'"NaN"', b"") and b"Infinity" not in body
    assert finite_json({"x": 1e308 * 10}) == {"x": None}


def test_a_results_call_on_a_document_with_non_finite_numbers_answers(tmp_path: Path) -> None:
    """Over real HTTP: a design study's results document holding an infinity (here a trial whose
    constraint cannot be evaluated has violation inf) is served, the infinity as null."""
    from services.api.main import create_app
    from tests.support.api import running

    settings = settings_for(tmp_path / "archive")
    with Coordinator(settings) as coord, running(create_app(settings, coord)) as url:
        import httpx

        from services.coordinator.results_view import StreamedResults, whole

        original = coord.results_stream

        def with_overflow(study_id: str, computed_only: bool = False) -> StreamedResults:
            document = original(study_id, computed_only).document()
            return whole({**document, "overflowed": [float("inf"), float("nan")]})

        coord.results_stream = with_overflow  # type: ignore[method-assign]
        request = StudyRequest.model_validate({"track": {"sleepers_each_side": 20},
                                               "frequencies": {"values": [100.0]}})
        study_id = coord.submit(request).id
        response = httpx.get(f"{url}/v1/studies/{study_id}/results", timeout=30)
    assert response.status_code == 200, response.text
    assert response.json()["overflowed"] == [None, None]


# --------------------------------------------------------------------------- 3: "singular" chunks


def _solved(doc: dict[str, Any]) -> tuple[Any, Any, dict[str, Any]]:
    from core.solver import solve

    variant = StudyRequest.model_validate(doc).resolve()[0]
    track, z, tz = variant.to_core()
    f = variant.frequency_hz
    return variant, f, solve(track, f, z_force=z, transfer_z=tz).arrays()


def _marked_singular(arrays: dict[str, Any], where: Any) -> dict[str, Any]:
    """`arrays` with core's singular marking (every result NaN, flagged) at `where`."""
    import numpy as np

    out = dict(arrays)
    for name, arr in arrays.items():
        if name not in ("frequency_hz", "z_force", "transfer_z") and arr.dtype.kind in "fc":
            arr = arr.copy()
            arr[where] = np.nan
            out[name] = arr
    out["decay_rate_unreliable"] = arrays["decay_rate_unreliable"].copy()
    out["decay_rate_unreliable"][where] = True
    return out


SMALL = {"track": {"sleepers_each_side": 10}, "excitation": {"z": 0.3},
         "frequencies": {"start": 100, "stop": 2000, "count": 16}}


def test_a_chunk_all_singular_is_refused_for_a_damped_and_for_a_partly_lossless_track() -> None:
    from schemas.chunk_check import result_problem

    variant, f, arrays = _solved(SMALL)
    everything = _marked_singular(arrays, slice(None))
    assert "damped track has no singular" in str(result_problem(everything, variant, f))
    one = _marked_singular(arrays, 5)
    assert "damped track has no singular" in str(result_problem(one, variant, f))
    lossless, f, arrays = _solved({**SMALL, "pad": {"loss_factor": 0.0}})
    assert result_problem(_marked_singular(arrays, 5), lossless, f) is None  # 1 of 16: allowed
    assert result_problem(_marked_singular(arrays, [5, 9]), lossless, f) is None  # 2 = 1/8
    problem = result_problem(_marked_singular(arrays, [1, 5, 9]), lossless, f)
    assert "3 of 16 frequencies singular" in str(problem), problem
    assert "16 of 16" in str(result_problem(_marked_singular(arrays, slice(None)), lossless, f))


def test_a_lessees_all_nan_singular_result_is_rejected_and_the_chunk_recomputed(
        tmp_path: Path) -> None:
    """The issue's reproducer on the bus: a worker with a valid lease publishes every value NaN,
    marked singular at every frequency. It is rejected (counted against it), the chunk is
    retried, and the study ends done with the real values."""
    import numpy as np

    from schemas.keys import Keys
    from schemas.messages import ChunkResult
    from services.bus.sessions import open_session, put
    from services.worker import compute
    from tests.services.test_coordinator_restart import lease

    settings = settings_for(tmp_path / "archive")
    request = StudyRequest.model_validate({**SMALL, "frequencies": {
        "start": 100, "stop": 2000, "count": 8}})
    with Coordinator(settings) as coord:
        study_id = coord.submit(request).id
        keys = Keys(settings.namespace)
        with open_session("client", connect=settings.listen) as rogue:
            task = lease(rogue, keys)
            forged = _marked_singular(compute(task), slice(None))
            put(rogue, keys.result(task.study_id, task.chunk_id), ChunkResult(
                study_id=task.study_id, chunk_id=task.chunk_id, worker_id="ghost",
                attempt=task.attempt, arrays=forged, lease_token=task.lease_token).to_bytes())
            assert coord.wait_for(lambda c: c.stats()["results_mismatched"] >= 1, timeout=30)
        assert coord.get(study_id).chunks_done == 0
        with worker_threads(settings, 1):
            try:
                status = coord.wait(study_id, timeout=60)
            finally:
                coord.drain()
        document = coord.results(study_id)
    assert status.status == "done", status
    values = document["variants"][0]["point_receptance"]["re"]
    assert len(values) == 8 and all(v is not None and np.isfinite(v) for v in values), values


# --------------------------------------------------------------------------- 4: access-log limiter


def test_the_suppression_summary_keeps_uvicorns_access_formatter_working_and_the_count(
        capsys: pytest.CaptureFixture[str]) -> None:
    """uvicorn's AccessFormatter unpacks exactly (client, method, path, version, status): the
    summary must not be spliced into such a record's args. Real formatter, real handlers."""
    import io
    import logging

    from uvicorn.logging import AccessFormatter

    from services.logs import RepeatFilter

    now = [0.0]
    access = logging.getLogger(f"uvicorn.access.t{uuid.uuid4().hex[:8]}")
    access.propagate = False
    access.setLevel(logging.INFO)
    out = io.StringIO()
    handler = logging.StreamHandler(out)
    handler.setFormatter(AccessFormatter('%(client_addr)s - "%(request_line)s" %(status_code)s',
                                         use_colors=False))
    access.addHandler(handler)
    summaries = logging.getLogger("services.logs")
    seen: list[logging.LogRecord] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            seen.append(record)

    keep = Keep()
    summaries.addHandler(keep)
    flt = RepeatFilter(window_s=10.0, burst=2, clock=lambda: now[0])
    access.addFilter(flt)
    try:
        for _ in range(5):
            access.info('%s - "%s %s HTTP/%s" %d', "127.0.0.1:5", "GET", "/healthz", "1.1", 200)
        now[0] = 10.0
        access.info('%s - "%s %s HTTP/%s" %d', "127.0.0.1:5", "GET", "/readyz", "1.1", 200)
    finally:
        access.removeHandler(handler)
        summaries.removeHandler(keep)
    assert "Logging error" not in capsys.readouterr().err
    lines = out.getvalue().splitlines()
    assert lines == ['127.0.0.1:5 - "GET /healthz HTTP/1.1" 200 OK'] * 2 + [
        '127.0.0.1:5 - "GET /readyz HTTP/1.1" 200 OK'], lines
    assert flt.suppressed == 3
    assert [r.getMessage() for r in seen] == [
        f"3 log lines suppressed in 10 s on {access.name} (burst 2 per kind)"]


# --------------------------------------------------------------------------- 5: connection flood


class _Flood:
    """A thread opening half-sent requests (a head never finished) until stopped; it keeps the
    last `keep` sockets open on its side (file descriptors are finite here too)."""

    def __init__(self, url: str, keep: int) -> None:
        import collections
        import threading

        host, port = url.removeprefix("http://").split(":")
        self.address = (host, int(port))
        self.sockets: collections.deque[Any] = collections.deque()
        self.keep, self.opened, self.refused = keep, 0, 0
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._run, name="flood", daemon=True)

    def _run(self) -> None:
        import socket

        while not self.stopped.is_set():
            try:
                s = socket.create_connection(self.address, timeout=5)
                s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ")
            except OSError:
                self.refused += 1
                continue  # closed by the server: open the next one
            self.sockets.append(s)
            self.opened += 1
            while len(self.sockets) > self.keep:
                self.sockets.popleft().close()

    def __enter__(self) -> _Flood:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stopped.set()
        self.thread.join(timeout=30)
        for s in self.sockets:
            s.close()


@pytest.mark.slow
def test_liveness_readiness_and_a_post_answer_during_a_flood_of_half_sent_requests(
        tmp_path: Path) -> None:
    """The issue's flood: far more half-sent requests than connection slots, none finished
    while the probes run (header timeout 60 s). Each probe still gets a slot: a new connection
    at the limit evicts the oldest one still waiting for its head."""
    import httpx

    from tests.support.faults import Cluster, poll_until

    with Cluster(tmp_path) as cluster:
        api = cluster.serve("api", connect=False, env={"RAILSWEEP_MAX_CONNECTIONS": "256",
                                                       "RAILSWEEP_HEADER_TIMEOUT": "60"})
        with _Flood(api.url, keep=2000) as flood:
            poll_until(lambda: flood.opened >= 600, 60, "the flood past the limit")
            before = flood.opened
            answers = []
            with httpx.Client(base_url=api.url, timeout=20) as http:
                for _ in range(3):
                    answers.append(http.get("/healthz", headers={"Connection": "close"})
                                   .status_code)
                    answers.append(http.get("/readyz", headers={"Connection": "close"})
                                   .status_code)
                posted = http.post("/v1/studies", json={
                    "track": {"sleepers_each_side": 10},
                    "frequencies": {"values": [100.0]}}, headers={"Connection": "close"})
            during = flood.opened - before
            print(f"flood: {before} half-sent requests before the probes, {during} during them, "
                  f"{flood.refused} refused at connect")
            assert flood.thread.is_alive()  # still flooding (at the rate the server accepts)
        assert answers == [200] * 6, answers
        assert posted.status_code == 202, posted.text
        text = api.proc.log_text()
        assert "Logging error" not in text
        assert "evicted" in text  # said (rate-limited), with a count


def test_an_unrestorable_archive_is_a_failed_study_over_http_and_its_calls_say_why(
        tmp_path: Path) -> None:
    import httpx

    from services.api.main import create_app
    from tests.support.api import running

    archive = tmp_path / "archive"
    archive.mkdir()
    foreign = uuid.uuid4().hex
    archive_path(archive, foreign).write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 5)  # cut header
    settings = settings_for(archive)
    with Coordinator(settings) as coord, running(create_app(settings, coord)) as url, \
            httpx.Client(base_url=url, timeout=30) as http:
        status = http.get(f"/v1/studies/{foreign}")
        listed = http.get("/v1/studies", params={"status": "failed"}).json()
        results = http.get(f"/v1/studies/{foreign}/results")
        cancel = http.delete(f"/v1/studies/{foreign}")
    assert status.status_code == 200 and status.json()["status"] == "failed", status.text
    assert "not restored" in status.json()["error"], status.json()
    assert [s["id"] for s in listed["data"]] == [foreign] and listed["count"] == 1
    for response in (results, cancel):
        assert response.status_code == 409, response.text
        assert response.headers["content-type"] == "application/problem+json"
        assert "could not be restored" in response.json()["detail"], response.text
    assert archive_path(archive, foreign).stat().st_size == 13  # left as it was
