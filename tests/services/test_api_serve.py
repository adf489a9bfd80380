"""`railsweep serve` as a user runs it: router, coordinator, a worker and uvicorn in one process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from services.client import Client, Unauthorized
from tests.support.api import free_port, small_study

TOKEN = "serve-test-" + uuid.uuid4().hex


@dataclass(frozen=True)
class Served:
    url: str
    proc: subprocess.Popen[str]
    log: Path


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    base = tmp_path_factory.mktemp("serve")
    port = free_port()
    env = {**os.environ, "RAILSWEEP_API_TOKEN": TOKEN, "RAILSWEEP_CHUNK_SIZE": "256"}
    cmd = [sys.executable, "-m", "services.cli", "-v", "serve", "--host", "127.0.0.1",
           "--port", str(port), "--listen", f"tcp/127.0.0.1:{free_port()}", "--workers", "1",
           "--namespace", f"serve{uuid.uuid4().hex[:8]}", "--archive", str(base / "archive")]
    log_path = base / "serve.log"
    with log_path.open("w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True,
                                cwd=Path(__file__).resolve().parents[2], env=env)
        url = f"http://127.0.0.1:{port}"
        try:
            _wait_healthy(url, proc)
            yield Served(url, proc, log_path)
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()


def _wait_healthy(url: str, proc: subprocess.Popen[str], timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.05)  # another process is starting: nothing to await here
    raise TimeoutError(f"railsweep serve not healthy on {url} (exit code {proc.poll()})")


def test_served_api_computes_a_study_with_the_token(
        served: Served) -> None:
    url = served.url
    with Client(url, token=TOKEN) as client:
        assert client.ready()
        status = client.wait(client.submit(small_study(name="served"))["id"], timeout=60)
        assert status["status"] == "done"
        assert len(client.results(status["id"])["variants"]) == 2
        assert client.workers()["count"] == 1


def test_served_api_refuses_requests_without_the_token(
        served: Served) -> None:
    url = served.url
    with Client(url) as anonymous, pytest.raises(Unauthorized):
        anonymous.list()
    with Client(url, token="wrong") as wrong, pytest.raises(Unauthorized):
        wrong.get("0123456789abcdef")


def test_sigterm_stops_everything_cleanly_and_the_token_is_never_logged(
        served: Served) -> None:
    httpx.get(f"{served.url}/v1/studies", headers={"Authorization": f"Bearer {TOKEN}"})
    served.proc.send_signal(signal.SIGTERM)  # what `docker stop` sends
    assert served.proc.wait(timeout=30) == 0
    with pytest.raises(httpx.TransportError):
        httpx.get(f"{served.url}/healthz", timeout=1)
    log = served.log.read_text()
    assert "GET /v1/studies" in log  # the access log is on, and ...
    assert TOKEN not in log  # ... no line of it, or of anything else, holds the token
    assert "stopping on signal SIGTERM" in log
    assert "stopped after" in log  # the worker finished and left
    assert "coordinator stopped" in log
