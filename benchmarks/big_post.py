"""Big sweeps: how long a 10^4-variant POST takes, /healthz while three run at once, a restart.

Run by hand: `python benchmarks/big_post.py [--variants 10000] [--posts 3] [--studies 7]`;
`--smoke` posts 100-variant studies (the suite's check). Against `railsweep serve --workers 0`
(nothing is computed). Printed: one POST alone and each of `--posts` concurrent POSTs, in
seconds (target: a 10^4-variant POST within 1 s), /healthz's worst and median latency while the
concurrent POSTs run (target <= 100 ms), serve's peak RSS, and the time and peak RSS of a restart
on the directory then holding `--studies` such studies, all cancelled but the last (issue 23's
seven-study directory: target <= 10 s, 500 MB).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.sweep import Serve, peak_rss_mb  # noqa: E402


def document(variants: int) -> dict:
    side = int(round(variants ** 0.5))
    return {"name": "big", "absorber": None,
            "frequencies": {"start": 100, "stop": 2000, "count": 16, "spacing": "log"},
            "sweep": {"pad.stiffness": [1e8 + 1e4 * i for i in range(side)],
                      "pad.loss_factor": [0.1 + 1e-3 * i for i in range(variants // side)]}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=10_000)
    parser.add_argument("--posts", type=int, default=3)
    parser.add_argument("--studies", type=int, default=7, help="studies in the restarted "
                        "directory (at least --posts + 1)")
    parser.add_argument("--smoke", action="store_true", help="100-variant POSTs")
    args = parser.parse_args(argv)
    if args.smoke:
        args.variants = 100
    args.studies = max(args.studies, args.posts + 1)
    doc = document(args.variants)
    with tempfile.TemporaryDirectory(prefix="railsweep-big-") as tmp:
        work = Path(tmp)
        archive = work / "archive"
        posts: list[float] = []
        ids: list[str] = []
        lags: list[float] = []
        with Serve(archive, 0, work / "serve.log") as s:
            s.wait_healthy()

            def post(into: list[float]) -> None:
                with httpx.Client(base_url=s.url, timeout=600.0) as http:
                    t0 = time.perf_counter()
                    response = http.post("/v1/studies", json=doc)
                    into.append(time.perf_counter() - t0)
                    response.raise_for_status()
                    ids.append(response.json()["id"])

            alone: list[float] = []
            post(alone)
            threads = [threading.Thread(target=post, args=(posts,)) for _ in range(args.posts)]
            for t in threads:
                t.start()
            with httpx.Client(base_url=s.url, timeout=60.0) as http:
                while any(t.is_alive() for t in threads):
                    t0 = time.perf_counter()
                    http.get("/healthz").raise_for_status()
                    lags.append(time.perf_counter() - t0)
                    time.sleep(0.01)
            for t in threads:
                t.join()
            while len(ids) < args.studies:
                post([])
            rss = peak_rss_mb(s.proc.pid)
            for study_id in ids[:-1]:  # the last one stays queued
                s.http.delete(f"/v1/studies/{study_id}").raise_for_status()
        with Serve(archive, 0, work / "serve.log") as s:
            t0 = time.perf_counter()
            s.wait_healthy()
            s.wait(lambda: all(s.http.get(f"/v1/studies/{i}").status_code == 200 for i in ids))
            restart = time.perf_counter() - t0
            rss_restart = peak_rss_mb(s.proc.pid)
    print(f"{args.posts} concurrent POSTs of {args.variants} variants x 16 frequencies; load "
          f"average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"POST seconds: alone {alone[0]:.2f}; {args.posts} at once "
          + ", ".join(f"{p:.2f}" for p in sorted(posts)) + "   (target: within 1 s)")
    print(f"/healthz during them: {len(lags)} probes, median {statistics.median(lags) * 1e3:.0f} "
          f"ms, worst {max(lags) * 1e3:.0f} ms   (target <= 100 ms)")
    print(f"serve peak RSS {rss:.0f} MB; restart with these {len(ids)} studies "
          f"({len(ids) - 1} cancelled): {restart:.2f} s, peak RSS {rss_restart:.0f} MB   "
          "(target <= 10 s, 500 MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
