"""Helpers of the fault, security, garbage and load tests (no tests here): real processes.

Every part runs as the user would run it: `python -m services.bus.router` (a standalone router),
`railsweep serve` (uvicorn, coordinator, optional local workers) and `railsweep worker`, each a
separate process on ephemeral 127.0.0.1 ports with its own log file. Expected results come from
the in-process `core.solver.solve` of the same document.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
from mcap.reader import make_reader

from core.solver import solve
from schemas.results import build_results_document
from schemas.study import StudyRequest
from services.archive.reader import archive_path, read_archive
from services.coordinator.planning import aligned_chunk_size

REPO = Path(__file__).resolve().parents[2]
CHUNK = aligned_chunk_size(1)  # the smallest chunk the coordinator plans (one solver block)
FINAL = ("done", "failed", "cancelled")
START_TIMEOUT_S = 60.0


def free_port() -> int:
    """A loopback TCP port that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def study_doc(name: str, chunks_per_variant: int = 1, sleepers: int = 30,
              variants: int = 2) -> dict[str, Any]:
    """A study document (examples/small.json shape) of `variants` x `chunks_per_variant` chunks."""
    doc = json.loads((REPO / "examples" / "small.json").read_text())
    doc["name"] = name
    doc["track"] = {**doc.get("track", {}), "sleepers_each_side": sleepers}
    doc["frequencies"] = {**doc["frequencies"], "count": chunks_per_variant * CHUNK}
    doc["variants"] = doc["variants"][:variants]
    return doc


def expected_results(doc: dict[str, Any], study_id: str) -> dict[str, Any]:
    """The results document of `doc` solved in this process with core.solver.solve."""
    request = StudyRequest.model_validate(doc)
    variants = request.resolve()
    arrays: dict[int | str, Any] = {}
    for v in variants:
        track, z_force, transfer_z = v.to_core()
        arrays[v.index] = solve(track, v.frequency_hz, z_force=z_force,
                                transfer_z=transfer_z).arrays()
    return build_results_document(request, arrays, study_id=study_id, status="done",
                                  variants=variants)


def same_json(a: Any, b: Any) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def archive_chunk_counts(archive_dir: Path, study_id: str) -> dict[str, int]:
    """Messages per topic of a finished archive, read with the mcap library's indexed reader."""
    with open(archive_path(archive_dir, study_id), "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    return {summary.channels[c].topic: n
            for c, n in summary.statistics.channel_message_counts.items()}


def assert_archive_holds_each_chunk_once(archive_dir: Path, study_id: str, total: int) -> None:
    """The archive is finished, `done`, and has exactly `total` distinct chunk messages."""
    done = read_archive(archive_path(archive_dir, study_id))
    assert done.complete and done.summary is not None and done.summary.status == "done"
    assert done.message_counts["/chunk"] == total == len(done.chunks), done.message_counts
    counts = archive_chunk_counts(archive_dir, study_id)
    assert counts["/chunk"] == total and counts["/summary"] == 1 and counts["/study"] == 1


def children(pid: int) -> list[int]:
    """Direct child pids of `pid` (Linux /proc)."""
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def alive(pid: int) -> bool:
    """True while `pid` runs (a zombie counts as gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def rss_bytes(pid: int) -> int:
    """Resident set size of `pid` in bytes (VmRSS of /proc/PID/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise ValueError(f"no VmRSS for pid {pid}")


def poll_until(predicate: Callable[[], Any], timeout: float, what: str,
               interval: float = 0.02) -> Any:
    """Call `predicate` until it returns something truthy; that value. TimeoutError naming `what`.

    Used only for state of another process that offers no event to await.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} not within {timeout} s")
        time.sleep(interval)


@dataclass
class Proc:
    """One child process with its log file."""

    name: str
    popen: subprocess.Popen[bytes]
    log: Path
    extra_pids: list[int] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def log_text(self) -> str:
        return self.log.read_text(errors="replace")

    def running(self) -> bool:
        return self.popen.poll() is None

    def kill(self) -> None:
        """SIGKILL (no clean-up at all), then reap."""
        self.extra_pids = sorted(set(self.extra_pids) | set(children(self.pid)))
        if self.running():
            self.popen.send_signal(signal.SIGKILL)
        self.popen.wait(timeout=10)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> int:
        """Ask the process to stop; SIGKILL it after `timeout` s; its exit code."""
        self.extra_pids = sorted(set(self.extra_pids) | set(children(self.pid)))
        if self.running():
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(timeout=10)
        _reap_orphans(self.extra_pids)
        return int(self.popen.returncode)


def _reap_orphans(pids: Sequence[int], timeout: float = 20.0) -> None:
    """Local workers exit when their parent dies (they watch a pipe); insist after `timeout`."""
    deadline = time.monotonic() + timeout
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)  # not our children: nothing to wait() on
    for pid in pids:
        if alive(pid):
            os.kill(pid, signal.SIGKILL)


def _env(extra: dict[str, str] | None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAILSWEEP_")}
    env["PYTHONPATH"] = str(REPO)
    env.update(extra or {})
    return env


class Cluster:
    """Processes of one test: router, API servers and workers, each stopped at the end."""

    def __init__(self, tmp: Path, namespace: str | None = None) -> None:
        self.tmp = tmp
        self.namespace = namespace or f"t{uuid.uuid4().hex[:12]}"
        self.archive = tmp / "archive"
        self.procs: list[Proc] = []
        self.router_endpoint = f"tcp/127.0.0.1:{free_port()}"

    def _spawn(self, name: str, args: Sequence[str], env: dict[str, str] | None = None,
               prefix: Sequence[str] = ()) -> Proc:
        log = self.tmp / f"{name}.log"
        with log.open("ab") as out:
            popen = subprocess.Popen([*prefix, *args], cwd=REPO, env=_env(env), stdout=out,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        proc = Proc(name, popen, log)
        self.procs.append(proc)
        return proc

    def router(self, name: str = "router") -> Proc:
        """A standalone router on `router_endpoint`; returns once it announced its listeners."""
        proc = self._spawn(name, [sys.executable, "-m", "services.bus.router", "-v",
                                  "--listen", self.router_endpoint])
        poll_until(lambda: "listening on" in proc.log_text() or not proc.running(),
                   START_TIMEOUT_S, f"router {name} listening")
        assert proc.running(), proc.log_text()[-3000:]
        return proc

    def worker(self, name: str, env: dict[str, str] | None = None) -> Proc:
        """`railsweep worker` connected to the standalone router."""
        return self._spawn(name, [sys.executable, "-m", "services.cli", "-v", "worker",
                                  "--connect", self.router_endpoint,
                                  "--namespace", self.namespace], env)

    def serve(self, name: str = "api", *, workers: int = 0, connect: bool = True,
              port: int | None = None, env: dict[str, str] | None = None,
              prefix: Sequence[str] = (), wait: bool = True,
              archive: Path | None = None) -> Server:
        """`railsweep serve` (client of the router, or with its own router when not `connect`)."""
        port = port or free_port()
        bus = ["--connect", self.router_endpoint] if connect else \
            ["--listen", self.router_endpoint]
        args = [sys.executable, "-m", "services.cli", "-v", "serve", "--host", "127.0.0.1",
                "--port", str(port), *bus, "--workers", str(workers),
                "--namespace", self.namespace, "--chunk-size", str(CHUNK),
                "--archive", str(archive or self.archive)]
        proc = self._spawn(name, args, env, prefix)
        server = Server(proc, f"http://127.0.0.1:{port}")
        if wait:
            server.wait_healthy()
        return server

    def close(self) -> None:
        for proc in reversed(self.procs):
            proc.stop()

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Server:
    """A `railsweep serve` process and its base URL."""

    proc: Proc
    url: str

    def wait_healthy(self, timeout: float = START_TIMEOUT_S) -> None:
        def healthy() -> bool:
            assert self.proc.running(), f"server exited: {self.proc.log_text()[-3000:]}"
            try:
                return httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200
            except httpx.TransportError:
                return False

        poll_until(healthy, timeout, f"{self.proc.name} healthy on {self.url}", interval=0.05)

    def http(self, token: str | None = None, timeout: float = 30.0) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, timeout=timeout, headers=headers)

    def wait_workers(self, count: int, timeout: float = START_TIMEOUT_S) -> list[dict[str, Any]]:
        """Block until /v1/workers lists `count` alive workers; those."""
        def enough() -> list[dict[str, Any]] | None:
            with self.http() as http:
                data = [w for w in http.get("/v1/workers").json()["data"] if w["alive"]]
            return data if len(data) >= count else None

        return list(poll_until(enough, timeout, f"{count} workers alive", interval=0.05))


def status_of(http: httpx.Client, study_id: str) -> dict[str, Any]:
    response = http.get(f"/v1/studies/{study_id}")
    response.raise_for_status()
    return dict(response.json())


def wait_final(url: str, study_id: str, timeout: float = 120.0) -> dict[str, Any]:
    """Follow the study's event stream (services.client) until it is final; its status."""
    from services.client import Client

    with Client(url, timeout=30) as client:
        return client.wait(study_id, timeout=timeout)


def wait_held(server: Server, timeout: float = 30.0) -> dict[str, str]:
    """Block until some worker holds a chunk; {worker id: 'study/chunk'} of the holders."""
    def held() -> dict[str, str] | None:
        with server.http() as http:
            data = http.get("/v1/workers").json()["data"]
        return {w["id"]: w["chunks_held"][0] for w in data if w["alive"] and w["chunks_held"]}

    return dict(poll_until(held, timeout, "a worker holding a chunk", interval=0.01))


def worker_pid(worker_id: str) -> int:
    """The pid inside a worker id (services.worker.new_worker_id: host-pid-random)."""
    return int(worker_id.rsplit("-", 2)[-2])
