"""In-process solve against the same sweep through the coordinator with 1 and 2 worker processes.

Run by hand: `python benchmarks/distributed.py [--count 20480] [--sleepers 100] [--repeat 2]`.
Prints, side by side: in-process compute time, wall time through the coordinator (router in this
process, spawned local workers, MCAP archive written as results arrive) with 1 and 2 workers, the
overhead ratio (1 worker / in-process; target <= 1.15), the 2-worker speed-up (1 worker / 2 workers;
target >= 1.7 on 2 cores) and the time from submission to the first accepted chunk. Workers are
started and connected before the clock starts. Results are checked bitwise against the in-process
solve. The machine may be shared: read the ratios, and rerun when other jobs were running.
"""

from __future__ import annotations

import argparse
import logging
import socket
import sys
import tempfile
import time
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.solver import solve  # noqa: E402
from schemas.chunk_check import compact  # noqa: E402
from schemas.study import StudyRequest  # noqa: E402
from services.coordinator.engine import Coordinator  # noqa: E402
from services.local import LocalWorkers  # noqa: E402
from services.settings import Settings  # noqa: E402
from services.worker import warm_up  # noqa: E402


def request(count: int, sleepers: int) -> StudyRequest:
    return StudyRequest.model_validate({
        "name": "benchmark", "track": {"sleepers_each_side": sleepers},
        "absorber": {"model": "beam", "length": 1.2},
        "frequencies": {"start": 20, "stop": 5000, "count": count, "spacing": "log"},
        "outputs": {"transfer_z": [0.6, 1.2]},
    }, context={"max_work": 10 * count})


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def in_process(req: StudyRequest) -> tuple[float, dict]:
    """One in-process solve after the same warm-up a worker does before it takes work."""
    warm_up()
    variant = req.resolve()[0]
    track, z_force, transfer_z = variant.to_core()
    t0 = time.perf_counter()
    arrays = solve(track, variant.frequency_hz, z_force=z_force, transfer_z=transfer_z).arrays()
    elapsed = time.perf_counter() - t0
    # in the form workers send (|u|^2 at the EN 15461 points), to compare bitwise
    return elapsed, compact(arrays)


def distributed(req: StudyRequest, workers: int, chunk_size: int,
                archive: Path) -> tuple[float, float, dict, int]:
    """(wall s, s to first chunk, arrays, chunks) for `workers` local worker processes."""
    settings = Settings(listen=[f"tcp/127.0.0.1:{free_port()}"], connect=[], workers=0,
                        chunk_size=chunk_size, archive=archive / f"w{workers}",
                        namespace=f"bench{uuid.uuid4().hex[:8]}", max_work=10**9)
    with Coordinator(settings) as coord, LocalWorkers(settings, workers):
        if not coord.wait_for(lambda c: sum(w.alive for w in c.workers()) >= workers, 120):
            raise RuntimeError(f"{workers} workers did not connect within 120 s")
        t0 = time.perf_counter()
        status = coord.submit(req)
        events = coord.events(status.id, after=0, timeout=600)
        while not any(e.kind == "chunk" for e in events):
            events = coord.events(status.id, after=0, timeout=600)
        first = time.perf_counter() - t0
        final = coord.wait(status.id, timeout=3600)
        wall = time.perf_counter() - t0
        if final.status != "done":
            raise RuntimeError(f"study {final.status}: {final.error}")
        compute = sum(r.elapsed_s for r in coord.chunk_log(status.id))
        print(f"  {workers} worker(s): {wall:.2f} s wall, {compute:.2f} s of solver time in the "
              f"workers ({compute / workers / wall:.0%} busy)", flush=True)
        return wall, first, coord.variant_arrays(status.id, 0) or {}, final.chunks_total


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=20480, help="frequency points (>= 20000)")
    p.add_argument("--sleepers", type=int, default=100, help="sleepers each side of the load")
    p.add_argument("--chunk-size", type=int, default=Settings.model_fields["chunk_size"].default)
    p.add_argument("--repeat", type=int, default=2,
                   help="rounds of the three runs, interleaved; the best of each is reported")
    p.add_argument("--smoke", action="store_true",
                   help="a tiny run (1,024 points, 10 sleepers, one round): the suite's check")
    args = p.parse_args(argv)
    if args.smoke:
        args.count, args.sleepers, args.repeat = 1024, 10, 1
        args.chunk_size = min(args.chunk_size, 256)
    logging.basicConfig(level=logging.ERROR)
    req = request(args.count, args.sleepers)
    local, one, two = [], [], []
    equal = True
    with tempfile.TemporaryDirectory() as tmp:
        for round_ in range(args.repeat):
            t_local, expected = in_process(req)
            local.append(t_local)
            root = Path(tmp) / f"round{round_}"
            one.append(distributed(req, 1, args.chunk_size, root))
            two.append(distributed(req, 2, args.chunk_size, root))
            equal &= all(run[2][k].tobytes() == v.tobytes() for run in (one[-1], two[-1])
                         for k, v in expected.items())
    t_local = min(local)
    t1, first1, _, chunks = min(one, key=lambda r: r[0])
    t2, first2, _, _ = min(two, key=lambda r: r[0])
    rows = [("in-process solve", t_local, None), ("coordinator, 1 worker", t1, first1),
            ("coordinator, 2 workers", t2, first2)]
    print(f"sweep: {args.count} frequencies, {args.sleepers} sleepers each side, absorbers; "
          f"{chunks} chunks of <= {args.chunk_size}; best of {args.repeat} interleaved rounds")
    print(f"{'':26s} {'wall s':>8s} {'first chunk s':>14s}")
    for name, wall, first in rows:
        print(f"{name:26s} {wall:8.2f} {'' if first is None else f'{first:14.2f}':>14s}")
    print(f"overhead ratio (1 worker / in-process): {t1 / t_local:.3f}  (target <= 1.15)")
    print(f"speed-up (1 worker / 2 workers):        {t1 / t2:.3f}  (target >= 1.7)")
    print(f"speed-up (in-process / 2 workers):      {t_local / t2:.3f}")
    print(f"results bitwise equal to in-process:    {equal}")
    return 0 if equal else 1


if __name__ == "__main__":
    raise SystemExit(main())
