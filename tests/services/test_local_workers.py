"""Which local workers `railsweep run` starts: a worker in its own process for small studies,
worker processes besides it only for studies big enough to repay their start."""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from schemas.study import StudyRequest
from services.archive.reader import read_archive
from services.local import SPAWN_MIN_POINTS, LocalPlan, local_plan
from services.runs import max_chunks, run_study, work_points
from services.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def worker_pid(worker_id: str) -> int:
    """The pid in a worker id (services.worker.new_worker_id: host-pid-random)."""
    return int(worker_id.rsplit("-", 2)[-2])


def default_settings(monkeypatch: pytest.MonkeyPatch, cores: int = 2, **kw: object) -> Settings:
    """Settings whose worker count is the default one (one per core), not one asked for."""
    monkeypatch.delenv("RAILSWEEP_WORKERS", raising=False)
    monkeypatch.setattr(os, "cpu_count", lambda: cores)
    return Settings(**kw)  # type: ignore[arg-type]


def test_a_small_study_gets_only_the_in_process_worker(monkeypatch: pytest.MonkeyPatch) -> None:
    settings = default_settings(monkeypatch)
    assert local_plan(settings, points=1, chunks=1) == LocalPlan(in_process=True, processes=0)
    assert local_plan(settings, SPAWN_MIN_POINTS - 1, chunks=40) == LocalPlan(True, 0)


def test_a_big_study_also_gets_a_process_per_other_core_but_never_more_than_chunks(
        monkeypatch: pytest.MonkeyPatch) -> None:
    assert local_plan(default_settings(monkeypatch, cores=4), SPAWN_MIN_POINTS, chunks=100) \
        == LocalPlan(True, 3)
    assert local_plan(default_settings(monkeypatch, cores=4), SPAWN_MIN_POINTS, chunks=2) \
        == LocalPlan(True, 1)
    # one chunk: nothing for a second worker to do, however big
    assert local_plan(default_settings(monkeypatch, cores=4), 10 * SPAWN_MIN_POINTS, chunks=1) \
        == LocalPlan(True, 0)
    assert local_plan(default_settings(monkeypatch, cores=1), SPAWN_MIN_POINTS, chunks=100) \
        == LocalPlan(True, 0)


def test_an_explicit_worker_count_is_that_many_processes(monkeypatch: pytest.MonkeyPatch) -> None:
    assert local_plan(Settings(workers=3), points=1, chunks=10) == LocalPlan(False, 3)
    assert local_plan(Settings(workers=3), points=1, chunks=2) == LocalPlan(False, 2)
    assert local_plan(Settings(workers=0), points=1, chunks=10) == LocalPlan(False, 0)
    monkeypatch.setenv("RAILSWEEP_WORKERS", "2")
    assert local_plan(Settings(), points=10 * SPAWN_MIN_POINTS, chunks=9) == LocalPlan(False, 2)


def test_work_points_count_every_variant_s_frequencies() -> None:
    request = StudyRequest.model_validate({
        "frequencies": {"start": 100, "stop": 1000, "count": 300},
        "variants": [{"name": "bare", "absorber": None}, {"name": "with"}]})
    assert work_points(request) == 600


def test_a_one_chunk_run_is_computed_in_the_run_s_own_process(tmp_path: Path) -> None:
    study = tmp_path / "one.json"
    study.write_text(json.dumps({"name": "one", "frequencies": {"values": [500.0]}}))
    env = {k: v for k, v in os.environ.items() if k not in ("RAILSWEEP_WORKERS",
                                                             "RAILSWEEP_ARCHIVE")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "-v", "run", str(study), "--out",
         str(tmp_path / "out"), "--no-plots", "--listen", f"tcp/127.0.0.1:{free_port()}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        env={**env, "PYTHONPATH": str(ROOT)})
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    assert "local worker process" not in err  # services.local logs each process it spawns
    assert "starting 1 in-process worker" in err
    assert " WARNING " not in err, err  # a normal run warns of nothing (no lost worker)
    (chunk,) = read_archive(tmp_path / "out" / "one.mcap").chunks.values()
    assert worker_pid(chunk.worker_id) == proc.pid


def test_a_big_run_spawns_worker_processes_besides_the_in_process_one(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    settings = default_settings(
        monkeypatch, listen=[f"tcp/127.0.0.1:{free_port()}"], chunk_size=256,
        namespace="bigrun", archive=tmp_path / "archive")
    request = StudyRequest.model_validate(
        {"name": "big", "frequencies": {"start": 100, "stop": 1000, "count": 600}})
    # the threshold scaled down to this study, so the test takes seconds, not a minute
    monkeypatch.setattr("services.local.SPAWN_MIN_POINTS", work_points(request))
    assert max_chunks(request, settings.chunk_size) > 1
    with caplog.at_level(logging.INFO, logger="services.local"):
        outputs = run_study(request, settings, tmp_path / "out", plots=False)
    started = [r.getMessage() for r in caplog.records if "local worker process" in r.getMessage()]
    assert len(started) == 1, started  # 2 cores: the in-process worker and one process
    assert any("in-process worker" in r.getMessage() for r in caplog.records)
    archived = read_archive(outputs.archive)
    assert archived.complete and len(archived.chunks) == max_chunks(request, 256)
    pids = {worker_pid(c.worker_id) for c in archived.chunks.values()}
    assert pids <= {os.getpid(), *(int(m.rsplit("pid ", 1)[1].rstrip(")")) for m in started)}


def test_an_interrupted_run_keeps_what_its_in_process_worker_computed_and_the_next_resumes_it(
        tmp_path: Path) -> None:
    import re
    import signal

    study = tmp_path / "long.json"  # ~47 chunks: seconds of solving, interrupted early
    study.write_text(json.dumps({"name": "long", "frequencies": {"start": 50, "stop": 3000,
                                                                 "count": 12000}}))
    env = {k: v for k, v in os.environ.items() if k not in ("RAILSWEEP_WORKERS",
                                                             "RAILSWEEP_ARCHIVE")}
    env.update(PYTHONPATH=str(ROOT), RAILSWEEP_CHUNK_SIZE="256")
    command = [sys.executable, "-m", "services.cli", "-v", "run", str(study), "--out",
               str(tmp_path / "out"), "--no-plots", "--listen", f"tcp/127.0.0.1:{free_port()}"]
    with subprocess.Popen(command, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                          text=True, cwd=tmp_path, env=env) as proc:
        assert proc.stderr is not None
        accepted = 0
        for line in proc.stderr:  # interrupt once a few chunks are in
            accepted += " accepted from " in line
            if accepted == 3:
                proc.send_signal(signal.SIGINT)
                break
        rest = proc.stderr.read()
        assert proc.wait(timeout=60) == 130, rest[-3000:]
    (left,) = (tmp_path / "out").glob("*.mcap")  # out/<id>.mcap, unfinished
    archived = read_archive(left)
    assert not archived.complete and 3 <= len(archived.chunks) < 47
    again = subprocess.run(command, capture_output=True, text=True, cwd=tmp_path, env=env,
                           timeout=180, check=False)
    assert again.returncode == 0, again.stderr[-3000:]
    missing = re.search(rf"study {archived.study_id} resumed: (\d+) of 47 chunks missing",
                        again.stderr)
    assert missing and int(missing.group(1)) == 47 - len(archived.chunks)
