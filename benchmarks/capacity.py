"""How many workers can one coordinator feed? Accepted chunk results per second, end to end.

Run by hand: `python benchmarks/capacity.py [--chunks 400] [--workers 3] [--chunk-size 512]`;
`--smoke` runs a tiny size (the suite does, so the script never rots).

A real Coordinator (embedded zenoh router on a loopback port, MCAP archive in a temp dir) hands
out the chunks of one sweep to simulated worker processes that answer every task at once with a
precomputed valid result of its frequency block (solved once per block at start-up, then reused:
the coordinator checks shapes, frequencies and positions, not values). Printed side by side, in one
run:

- accepted results per second (binary frames on the bus, protobuf /chunk records in the archive,
  chunk events encoded only when a stream asks);
- the per-chunk cost of the archive record alone: format 1's JSON lists (encode_array +
  json.dumps) against format 2's protobuf record (chunk_codec.encode_chunk), and their ratio;
- today's compute time of one chunk (core.solver.solve of the same block) and so the number of
  workers one coordinator keeps busy: rate x chunk compute time;
- the coordinator's engine-thread and archive-thread profiles (top functions by own time).

The machine may be shared: read the ratios, and rerun when other jobs were running.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import logging
import multiprocessing as mp
import os
import pstats
import socket
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))



def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def study_doc(chunks: int, chunk_size: int, blocks: int) -> dict[str, Any]:
    """A pad-stiffness sweep of chunks / blocks variants x blocks frequency blocks."""
    variants = max(1, chunks // blocks)
    return {"name": "capacity", "track": {"sleepers_each_side": 30},
            "absorber": {}, "outputs": {"transfer_z": [0.6]},
            "frequencies": {"start": 50, "stop": 5000, "count": blocks * chunk_size,
                            "spacing": "log"},
            "sweep": {"pad.stiffness": [1e8 + 1e5 * i for i in range(variants)]}}


def precompute(doc: dict[str, Any], chunk_size: int) -> tuple[dict[float, dict[str, Any]], float]:
    """Arrays of each frequency block (keyed by its first frequency) and seconds per block."""
    from core.solver import solve
    from schemas.chunk_check import compact  # what a worker sends
    from schemas.study import StudyRequest

    request = StudyRequest.model_validate(doc, context={"max_work": 10**9})
    v = request.resolve()[0]
    track, z, tz = v.to_core()
    out: dict[float, dict[str, Any]] = {}
    solve(track, v.frequency_hz[:8], z_force=z, transfer_z=tz)  # warm
    t0 = time.perf_counter()
    for start in range(0, v.frequency_hz.size, chunk_size):
        f = v.frequency_hz[start:start + chunk_size]
        out[float(f[0])] = compact(solve(track, f, z_force=z, transfer_z=tz).arrays())
    per_block = (time.perf_counter() - t0) / len(out)
    return out, per_block


def sim_worker(endpoint: str, namespace: str, doc: dict[str, Any], chunk_size: int,
               ready: Any, index: int) -> None:
    """A worker that answers every task at once with its block's precomputed arrays."""
    from schemas.keys import Keys
    from schemas.messages import ChunkResult, ChunkTask, IdleReply, WorkRequest, decode_message
    from services.bus.sessions import open_session, put

    blocks, _ = precompute(doc, chunk_size)
    keys = Keys(namespace)
    worker_id = f"sim{index}-{uuid.uuid4().hex[:6]}"
    with open_session("client", connect=[endpoint]) as session:
        token = session.liveliness().declare_token(keys.worker(worker_id))
        ready.set()
        idle = 0
        while idle < 3:
            request = WorkRequest(worker_id=worker_id, capacity=1).to_bytes()
            task = None
            for reply in session.get(keys.work, payload=request, timeout=15):
                if reply.ok is not None:
                    msg = decode_message(reply.ok.payload.to_bytes())
                    if isinstance(msg, ChunkTask):
                        task = msg
                    elif isinstance(msg, IdleReply):
                        idle += 1
            if task is None:
                continue
            idle = 0
            arrays = blocks[float(task.frequency_hz[0])]
            result = ChunkResult(study_id=task.study_id, chunk_id=task.chunk_id,
                                 worker_id=worker_id, attempt=task.attempt, arrays=arrays,
                                 lease_token=task.lease_token)
            put(session, keys.result(task.study_id, task.chunk_id), result.to_bytes())
        token.undeclare()


def encoding_costs(arrays: dict[str, Any], repeat: int = 20) -> dict[str, float]:
    """Seconds per chunk to build its archive record: format 1 (JSON lists) and 2 (protobuf)."""
    from services.archive.records import encode_array

    try:
        from services.archive.chunk_codec import encode_chunk
    except ImportError:  # a tree from before format 2
        def encode_chunk(**kwargs: Any) -> bytes:
            return b"-"

    ids = {"study_id": "0" * 32, "chunk_id": "1" * 24, "variant_id": "2" * 64,
           "worker_id": "w", "attempt": 1, "elapsed_s": 0.1}

    def json_lists() -> bytes:
        return json.dumps({**ids, "frequency_hz": arrays["frequency_hz"].tolist(),
                           "arrays": {k: encode_array(a) for k, a in arrays.items()}},
                          separators=(",", ":")).encode()

    def protobuf() -> bytes:
        return encode_chunk(**ids, frequency_hz=arrays["frequency_hz"], arrays=arrays)

    out = {}
    for name, fn in (("json lists", json_lists), ("protobuf", protobuf)):
        t0 = time.perf_counter()
        for _ in range(repeat):
            data = fn()
        out[name] = (time.perf_counter() - t0) / repeat
        out[name + " bytes"] = len(data)
    return out


def thread_cpu() -> dict[str, float]:
    """CPU seconds so far of each Python thread of this process, by thread name."""
    out: dict[str, float] = {}
    for t in threading.enumerate():
        if t.ident is None:
            continue
        try:
            clock = time.pthread_getcpuclockid(t.ident)
            out[t.name] = out.get(t.name, 0.0) + time.clock_gettime(clock)
        except (OSError, AttributeError):
            continue  # gone meanwhile, or not Linux
    return out


class _Profiled:
    """cProfile of chosen coordinator threads (engine, archive writer)."""

    def __init__(self) -> None:
        self.profiles: dict[str, cProfile.Profile] = {}

    def wrap(self, name: str, fn: Any) -> Any:
        def run(*args: Any, **kwargs: Any) -> Any:
            prof = cProfile.Profile()
            self.profiles[name] = prof
            prof.enable()
            try:
                return fn(*args, **kwargs)
            finally:
                prof.disable()
        return run

    def report(self, top: int = 14) -> str:
        out = io.StringIO()
        for name, prof in self.profiles.items():
            out.write(f"--- {name} thread, top {top} by own time\n")
            pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(top)
        return out.getvalue()


def run(doc: dict[str, Any], chunk_size: int, workers: int,
        profile: bool) -> tuple[float, float, int, str]:
    """(accepted results per second, coordinator CPU seconds per chunk, chunks, profile text) of
    one run. The CPU time is the coordinator process's (every thread: engine, archive, zenoh),
    from submit to done: unlike the rate it hardly depends on what else runs on the machine."""
    import services.coordinator.archive_jobs as jobs_mod
    import services.coordinator.engine as engine_mod
    from schemas.study import StudyRequest
    from services.coordinator.engine import Coordinator
    from services.settings import Settings

    profiled = _Profiled()
    orig_engine = engine_mod.Coordinator._engine
    orig_archive = jobs_mod.ArchiveJobs._run
    if profile:
        engine_mod.Coordinator._engine = profiled.wrap("engine", orig_engine)  # type: ignore
        jobs_mod.ArchiveJobs._run = profiled.wrap("archive", orig_archive)  # type: ignore
    endpoint = f"tcp/127.0.0.1:{_port()}"
    namespace = f"cap{uuid.uuid4().hex[:8]}"
    try:
        with tempfile.TemporaryDirectory() as tmp:
            settings = Settings(listen=[endpoint], connect=[], namespace=namespace,
                                archive=Path(tmp), workers=0, chunk_size=chunk_size,
                                lease_seconds=600, max_work=10**9, api_token=None)
            ctx = mp.get_context("spawn")
            with Coordinator(settings) as coord:
                events = [ctx.Event() for _ in range(workers)]
                procs = [ctx.Process(target=sim_worker, args=(endpoint, namespace, doc,
                                                              chunk_size, events[i], i))
                         for i in range(workers)]
                for p in procs:
                    p.start()
                for e in events:
                    e.wait(120)
                coord.wait_for(lambda c: sum(w.alive for w in c.workers()) >= workers, 60)
                request = StudyRequest.model_validate(doc, context={"max_work": 10**9})
                t0, cpu0, threads0 = time.perf_counter(), time.process_time(), thread_cpu()
                status = coord.submit(request)
                final = coord.wait(status.id, timeout=600)
                elapsed, cpu = time.perf_counter() - t0, time.process_time() - cpu0
                threads = {name: cpu_s - threads0.get(name, 0.0)
                           for name, cpu_s in thread_cpu().items()}
                for p in procs:
                    p.join(60)
                assert final.status == "done", final
                n = status.chunks_total
                split = ", ".join(f"{name} {s_ * 1e3 / n:.2f}" for name, s_ in
                                  sorted(threads.items(), key=lambda kv: -kv[1]) if s_ > 0)
                rest = (cpu - sum(threads.values())) * 1e3 / n
                split += f", other threads (zenoh runtime) {rest:.2f}"
                return (n / elapsed, cpu / n, n,
                        f"coordinator CPU per chunk by thread, ms: {split}\n" + profiled.report())
    finally:
        engine_mod.Coordinator._engine = orig_engine  # type: ignore[method-assign]
        jobs_mod.ArchiveJobs._run = orig_archive  # type: ignore[method-assign]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chunks", type=int, default=400)
    parser.add_argument("--workers", type=int, default=3)
    parser.add_argument("--chunk-size", type=int, default=512)
    parser.add_argument("--blocks", type=int, default=8, help="frequency blocks per variant")
    parser.add_argument("--no-profile", action="store_true")
    parser.add_argument("--smoke", action="store_true",
                        help="a tiny run (8 chunks, 1 worker, no profile): the suite's check")
    args = parser.parse_args(argv)
    if args.smoke:
        args.chunks, args.workers, args.chunk_size, args.blocks = 8, 1, 1, 2
        args.no_profile = True
    logging.basicConfig(level=logging.WARNING)
    from services.coordinator.planning import aligned_chunk_size

    chunk_size = aligned_chunk_size(args.chunk_size)
    doc = study_doc(args.chunks, chunk_size, args.blocks)
    blocks, per_block = precompute(doc, chunk_size)
    costs = encoding_costs(next(iter(blocks.values())), repeat=2 if args.smoke else 20)
    rate, cpu, n, prof = run(doc, chunk_size, args.workers, profile=not args.no_profile)
    print(f"chunks {n} of {chunk_size} frequencies, {args.workers} simulated workers, "
          "coordinator + archive on this machine")
    print(f"accepted results/s: {rate:8.1f}   (load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores)")
    print(f"coordinator CPU per accepted chunk: {cpu * 1e3:.2f} ms -> bound of one busy core "
          f"{1 / cpu:.0f} results/s")
    print(f"archive record of one chunk: JSON lists (format 1) {costs['json lists'] * 1e3:.2f} ms "
          f"({costs['json lists bytes'] / 1e3:.0f} kB), protobuf (format 2) "
          f"{costs['protobuf'] * 1e3:.3f} ms ({costs['protobuf bytes'] / 1e3:.0f} kB); ratio "
          f"{costs['json lists'] / costs['protobuf']:.0f}x")
    print(f"compute time of one chunk today: {per_block:.3f} s -> one coordinator feeds about "
          f"{rate * per_block:.0f} workers")
    print("goal: >= 1000 results/s on 2 cores;", "met" if rate >= 1000 else
          "not met: see the profile for the bottleneck")
    print(prof)


if __name__ == "__main__":
    main()
