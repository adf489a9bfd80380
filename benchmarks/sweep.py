"""A bare-track sweep end to end: in-process solve, `railsweep run`, `railsweep serve` + 2 workers.

Run by hand: `python benchmarks/sweep.py [--variants 48] [--count 8192]` (issue 23's sweep:
48 variants x 8,192 frequencies = 393,216 points); `--smoke` runs 4 x 512 (the suite's check).

Printed side by side, in one run: the in-process solve of every variant (after the warm-up a
worker does), `railsweep run` (a fresh process, its own workers) and `railsweep serve --workers 2`
(from the POST to done, workers connected before the clock starts) with their ratios to the
in-process solve (targets 1.3x and 0.8x); serve's peak RSS through the study (VmHWM of the serve
process, workers apart; target 400 MB) and after a JSON and a Parquet results GET (streamed a
batch of variants at a time); then serve restarted on the
same archive directory: seconds until the study answers, and that process's peak RSS. The
machine may be shared: read the ratios, and rerun when other jobs were running.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def document(variants: int, count: int) -> dict[str, Any]:
    return {"name": "sweep", "absorber": None,
            "frequencies": {"start": 50, "stop": 5000, "count": count, "spacing": "log"},
            "sweep": {"pad.stiffness": [1.0e8 + 2.0e6 * i for i in range(variants)]}}


def in_process(doc: dict[str, Any]) -> float:
    from core.solver import solve
    from schemas.study import StudyRequest
    from services.worker import warm_up

    warm_up()
    variants = StudyRequest.model_validate(doc, context={"max_work": 10**9}).resolve()
    # the first variant solved once untimed: a cold kernel cache (a new checkout) would otherwise
    # put compilation into the reference (8.4 s instead of 3.8 s measured side by side)
    track, z, tz = variants[0].to_core()
    solve(track, variants[0].frequency_hz[:512], z_force=z, transfer_z=tz).arrays()
    t0 = time.perf_counter()
    for v in variants:
        track, z, tz = v.to_core()
        solve(track, v.frequency_hz, z_force=z, transfer_z=tz).arrays()
    return time.perf_counter() - t0


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAILSWEEP_")}
    env["PYTHONPATH"] = str(ROOT)
    env["RAILSWEEP_MAX_WORK"] = str(10**9)
    return env


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "services.cli", *args]


def timed_run(doc_path: Path, work: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(cli("run", str(doc_path), "--out", str(work / "run-out"), "--archive",
                       str(work / "run-archive"), "--no-plots", "-q", "--listen",
                       f"tcp/127.0.0.1:{free_port()}"),
                   check=True, cwd=work, env=_env(), stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class Serve:
    """`railsweep serve` as a process on free ports; stopped with SIGINT on exit."""

    def __init__(self, archive: Path, workers: int, log: Path) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        with open(log, "ab") as out:
            self.proc = subprocess.Popen(
                cli("serve", "--host", "127.0.0.1", "--port", str(self.port), "--listen",
                    f"tcp/127.0.0.1:{free_port()}", "--archive", str(archive), "--workers",
                    str(workers)), env=_env(), stdout=out, stderr=out)
        self.http = httpx.Client(base_url=self.url, timeout=120.0)

    def wait_healthy(self, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError("serve exited")
            try:
                if self.http.get("/healthz").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("serve not healthy")
            time.sleep(0.05)

    def wait(self, predicate: Any, timeout: float = 3600.0) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                raise RuntimeError("timed out")
            time.sleep(0.05)

    def __enter__(self) -> Serve:
        return self

    def __exit__(self, *exc: object) -> None:
        self.http.close()
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def served(doc: dict[str, Any], work: Path, workers: int) -> dict[str, float]:
    archive = work / "serve-archive"
    out: dict[str, float] = {}
    with Serve(archive, workers, work / "serve.log") as s:
        s.wait_healthy()
        s.wait(lambda: sum(w["alive"] for w in s.http.get("/v1/workers").json()["data"])
               >= workers)
        t0 = time.perf_counter()
        study_id = s.http.post("/v1/studies", json=doc).json()["id"]
        s.wait(lambda: s.http.get(f"/v1/studies/{study_id}").json()["status"] in
               ("done", "failed", "cancelled"))
        out["wall"] = time.perf_counter() - t0
        out["rss_study"] = peak_rss_mb(s.proc.pid)
        t0 = time.perf_counter()
        body = s.http.get(f"/v1/studies/{study_id}/results").content
        out["results_s"], out["results_mb"] = time.perf_counter() - t0, len(body) / 1e6
        out["rss_results"] = peak_rss_mb(s.proc.pid)
        t0 = time.perf_counter()
        body = s.http.get(f"/v1/studies/{study_id}/results", params={"format": "parquet"}).content
        out["parquet_s"], out["parquet_mb"] = time.perf_counter() - t0, len(body) / 1e6
        out["rss_parquet"] = peak_rss_mb(s.proc.pid)
    out["archive_mb"] = sum(p.stat().st_size for p in archive.glob("*.mcap")) / 1e6
    with Serve(archive, 0, work / "serve.log") as s:
        t0 = time.perf_counter()
        s.wait_healthy()
        s.wait(lambda: s.http.get(f"/v1/studies/{study_id}").status_code == 200)
        out["restart_s"] = time.perf_counter() - t0
        out["rss_restart"] = peak_rss_mb(s.proc.pid)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=48)
    parser.add_argument("--count", type=int, default=8192)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--smoke", action="store_true", help="4 variants x 512 frequencies")
    parser.add_argument("--serve-only", action="store_true",
                        help="only serve + workers, RSS and restart (e.g. for a 10^6-point run)")
    args = parser.parse_args(argv)
    if args.smoke:
        args.variants, args.count = 4, 512
    doc = document(args.variants, args.count)
    with tempfile.TemporaryDirectory(prefix="railsweep-sweep-") as tmp:
        work = Path(tmp)
        doc_path = work / "sweep.json"
        doc_path.write_text(json.dumps(doc))
        solve_s = float("nan") if args.serve_only else in_process(doc)
        run_s = float("nan") if args.serve_only else timed_run(doc_path, work)
        s = served(doc, work, args.workers)
    points = args.variants * args.count
    print(f"sweep: {args.variants} variants x {args.count} frequencies = {points} points, bare "
          f"track; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"in-process solve:             {solve_s:8.2f} s")
    print(f"railsweep run:                {run_s:8.2f} s   ratio {run_s / solve_s:5.2f} "
          "(target <= 1.3)")
    print(f"serve + {args.workers} workers:             {s['wall']:8.2f} s   ratio "
          f"{s['wall'] / solve_s:5.2f} (target <= 0.8)")
    print(f"serve peak RSS: {s['rss_study']:.0f} MB through the study (target <= 400), "
          f"{s['rss_results']:.0f} MB after a JSON results GET ({s['results_mb']:.1f} MB in "
          f"{s['results_s']:.2f} s), {s['rss_parquet']:.0f} MB after a Parquet one "
          f"({s['parquet_mb']:.1f} MB in {s['parquet_s']:.2f} s); archive "
          f"{s['archive_mb']:.1f} MB")
    print(f"restart on the archive: study answers after {s['restart_s']:.2f} s, peak RSS "
          f"{s['rss_restart']:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
