"""The `railsweep` command: argument parsing, each subcommand delegating to the module that owns it.

Exit codes: 0 success, 1 the work failed (study failed, service error), 2 bad usage or an invalid
study document (the message names the field), 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from services.cli.design import calibrate_document, summary_lines
from services.cli.documents import load_results, read_study_documents, validate_study
from services.cli.errors import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    CommandFailed,
    UsageError,
)
from services.cli.submit import submit_batch
from services.cli.terminal import ProgressBar, say
from services.ids import safe_name
from services.runs import run_study

log = logging.getLogger("railsweep.cli")


# --------------------------------------------------------------------------- settings


def build_settings(args: argparse.Namespace) -> Any:
    """One Settings object from the environment, overridden by the flags given."""
    from pydantic import ValidationError

    from services.settings import Settings

    overrides: dict[str, Any] = {}
    for flag in ("listen", "connect", "namespace", "workers", "chunk_size", "archive", "host",
                 "port", "api_token"):
        value = getattr(args, flag, None)
        if value is not None:
            overrides[flag] = value
    try:
        return Settings(**overrides)
    except ValidationError as exc:
        msgs = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}"
                         for e in exc.errors(include_url=False))
        raise UsageError(f"invalid settings: {msgs}") from exc


def local_worker_settings(args: argparse.Namespace) -> Any:
    """build_settings, refusing an embedded router on port 0 when local workers must reach it."""
    from services.settings import EphemeralPortError

    settings = build_settings(args)
    if settings.embedded and settings.workers > 0:
        try:
            settings.worker_endpoints()
        except EphemeralPortError as exc:
            raise UsageError(str(exc)) from exc
    return settings


# --------------------------------------------------------------------------- the embedded run


# --------------------------------------------------------------------------- batch submission


# --------------------------------------------------------------------------- subcommands


def cmd_run(args: argparse.Namespace) -> int:
    """Compute a study on local workers through the embedded router and coordinator."""
    (source, doc), *rest = read_study_documents(args.study)
    if rest:
        raise UsageError(f"{args.study}: `run` takes one study; use `submit` for batches")
    if getattr(args, "measured", None) is not None:
        doc = calibrate_document(doc, args.measured, source)
    request = validate_study(doc, source)
    settings = local_worker_settings(args)
    if settings.workers == 0:
        log.warning("no local workers (--workers 0): the study waits for workers started with "
                    "`railsweep worker --connect %s`",
                    ",".join(settings.connect or settings.listen))
    out_dir = Path(args.out)
    outputs = run_study(request, settings, out_dir, plots=not args.no_plots,
                        progress=None if args.quiet else ProgressBar,
                        fallback_name=Path(args.study).stem)
    say(f"results: {outputs.results}")
    say(f"archive: {outputs.archive}")
    if outputs.plots:
        say(f"plots:   {len(outputs.plots)} PNG in {out_dir} "
             f"({', '.join(p.name for p in outputs.plots)})")
    for line in summary_lines(json.loads(outputs.results.read_text(encoding="utf-8"))):
        say(line)
    return EXIT_OK


def cmd_serve(args: argparse.Namespace) -> int:
    """Start the HTTP API with the coordinator (embedded router and local workers by default)."""
    from services.api.server import serve

    serve(local_worker_settings(args))
    return EXIT_OK


def cmd_worker(args: argparse.Namespace) -> int:
    """Start one worker that pulls chunks from a coordinator over zenoh."""
    from services.worker import main as worker_main

    result = worker_main(build_settings(args))
    return int(result) if isinstance(result, int) else EXIT_OK


def cmd_router(args: argparse.Namespace) -> int:
    """Run a standalone zenoh router (router mode, multicast scouting off) until SIGTERM/SIGINT."""
    from services.bus.router import run_from_args

    return run_from_args(args)


DEFAULT_API_URL = "http://127.0.0.1:8000"


def _client(args: argparse.Namespace) -> Any:
    import os

    from services.client import Client

    url = args.api or os.environ.get("RAILSWEEP_API_URL") or DEFAULT_API_URL
    token = args.token or os.environ.get("RAILSWEEP_API_TOKEN") or None
    return Client(url, token=token)


def cmd_submit(args: argparse.Namespace) -> int:
    """Submit studies (files or JSON lines) with content-derived idempotency keys."""
    docs: list[tuple[str, dict[str, Any]]] = []
    for path in args.studies:
        docs.extend(read_study_documents(path))
    for source, doc in docs:
        validate_study(doc, source)  # fail before anything is sent
    with _client(args) as client:
        ok = submit_batch(client, docs, wait=args.wait,
                          out_dir=Path(args.out) if args.out else None, progress=not args.quiet)
    return EXIT_OK if ok else EXIT_FAILED


def cmd_status(args: argparse.Namespace) -> int:
    """Print a study's status as JSON."""
    with _client(args) as client:
        say(json.dumps(client.status(args.id), indent=2, default=str))
    return EXIT_OK


def cmd_results(args: argparse.Namespace) -> int:
    """Print (or write with --out) a study's results document."""
    with _client(args) as client:
        doc = client.results(args.id)
    text = json.dumps(doc, indent=None if args.out else 2)
    if args.out:
        Path(args.out).write_text(text, encoding="utf-8")
        say(f"results: {args.out}")
    else:
        say(text)
    return EXIT_OK


def cmd_cancel(args: argparse.Namespace) -> int:
    """Cancel a study."""
    with _client(args) as client:
        say(json.dumps(client.cancel(args.id), indent=2, default=str))
    return EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    """Print, plot, rebuild or re-publish an archived study (services.cli.replay)."""
    from services.cli.replay import main as replay_main

    result = replay_main(args)
    return int(result) if isinstance(result, int) else EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    """Write the standard plots of a results document or archive."""
    from services.design.plots import DESIGN_PLOTS, PlotUnavailable, design_plot
    from services.results.plots import UnknownQuantity, write_standard_plots
    from services.results.series import QuantityUnavailable

    doc = load_results(args.source)
    name = safe_name((doc.get("study") or {}).get("name"), Path(args.source).stem)
    wanted = args.quantity or []
    design = [q for q in wanted if q in DESIGN_PLOTS]
    standard = [q for q in wanted if q not in DESIGN_PLOTS]
    out = Path(args.out)
    try:
        paths = [] if design and not standard else write_standard_plots(
            doc, out, prefix=f"{name}-", quantities=standard or None)
        if "optimization" in doc and not wanted:
            from services.design.plots import write_design_plots

            paths += write_design_plots(doc, out, prefix=f"{name}-")
        for q in design:
            path = out / f"{name}-{q}.png"
            path.write_bytes(design_plot(doc, q))
            paths.append(path)
    except (UnknownQuantity, QuantityUnavailable, PlotUnavailable) as exc:
        raise UsageError(str(exc.args[0] if exc.args else exc)) from exc
    for p in paths:
        say(f"plot: {p}")
    return EXIT_OK


def cmd_paper(args: argparse.Namespace) -> int:
    """Recompute the paper's figures and tables and write DIR/report.md."""
    from services.paper.report import reproduce_paper

    if args.count < 20:
        raise UsageError(f"--count must be at least 20 frequencies, got {args.count}")
    report = reproduce_paper(local_worker_settings(args), Path(args.out),
                             progress=None if args.quiet else ProgressBar, count=args.count)
    say(f"report: {report}")
    return EXIT_OK


# --------------------------------------------------------------------------- parser


def _add_bus_flags(p: argparse.ArgumentParser, *, listen: bool = True, connect: bool = False,
                   workers: bool = True, chunks: bool = True) -> None:
    if listen:
        p.add_argument("--listen", help="zenoh endpoint(s) of the embedded router, comma "
                       "separated (default tcp/127.0.0.1:7447; env RAILSWEEP_LISTEN)")
    if connect:
        p.add_argument("--connect", help="zenoh endpoint(s) to connect to, e.g. tcp/HOST:7447 "
                       "(env RAILSWEEP_CONNECT)")
    if workers:
        p.add_argument("--workers", type=int, help="local worker processes (default: one per "
                       "core; 0 for none; env RAILSWEEP_WORKERS)")
    p.add_argument("--namespace", help="key namespace railsweep/<ns>/... (env RAILSWEEP_NAMESPACE)")
    if chunks:
        p.add_argument("--chunk-size", dest="chunk_size", type=int,
                       help="frequency points per chunk (env RAILSWEEP_CHUNK_SIZE)")


def _add_api_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--api", default=None, help="base URL of the service "
                   "(default $RAILSWEEP_API_URL or http://127.0.0.1:8000)")
    p.add_argument("--token", default=None, help="API bearer token (default $RAILSWEEP_API_TOKEN)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of `railsweep` (one subparser per subcommand)."""
    parser = argparse.ArgumentParser(
        prog="railsweep",
        description="Frequency sweeps of railway track with rail vibration absorbers "
                    "(Liu, Wu & Li 2009 model) on zenoh workers.")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output on stderr (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("run", help="compute a study locally (embedded router and workers)")
    p.add_argument("study", type=Path, help="study document (JSON)")
    p.add_argument("--out", default="out", help="output directory (default ./out)")
    p.add_argument("--archive", type=Path, help="archive directory (env RAILSWEEP_ARCHIVE)")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_bus_flags(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("calibrate", help="fit a study's calibrate parameters to measured decay "
                       "rates (CSV: band centre Hz, decay rate dB/m), computed locally")
    p.add_argument("study", type=Path, help="study document (JSON) with a calibrate block")
    p.add_argument("--measured", type=Path, required=True, metavar="FILE.csv",
                   help="measured EN 15461 decay rates: band centre (Hz), decay rate (dB/m)")
    p.add_argument("--out", default="out", help="output directory (default ./out)")
    p.add_argument("--archive", type=Path, help="archive directory (env RAILSWEEP_ARCHIVE)")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_bus_flags(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("serve", help="run the HTTP API with coordinator and local workers")
    p.add_argument("--host", help="HTTP bind address (default 127.0.0.1; env RAILSWEEP_HOST)")
    p.add_argument("--port", type=int, help="HTTP port (default 8000; env RAILSWEEP_PORT)")
    p.add_argument("--archive", type=Path, help="archive directory (env RAILSWEEP_ARCHIVE)")
    _add_bus_flags(p, connect=True)
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("worker", help="run one worker connected to a coordinator's router")
    _add_bus_flags(p, listen=False, connect=True, workers=False, chunks=False)
    p.set_defaults(func=cmd_worker)

    p = sub.add_parser("router", help="standalone zenoh router (router mode, no multicast "
                       "scouting) that API and workers connect to")
    from services.bus.router import add_arguments as add_router_arguments

    add_router_arguments(p)
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("submit", help="submit studies to a running service")
    p.add_argument("studies", nargs="+", type=Path,
                   help="study documents (JSON), or JSON-lines files (.jsonl) of studies")
    p.add_argument("--wait", action="store_true", help="wait for the studies and download "
                   "results and archives")
    p.add_argument("--out", help="directory for the downloads of --wait (default ./out)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_api_flags(p)
    p.set_defaults(func=cmd_submit)

    for name, func, text in (("status", cmd_status, "status of a submitted study"),
                             ("results", cmd_results, "results document of a study"),
                             ("cancel", cmd_cancel, "cancel a study")):
        p = sub.add_parser(name, help=text)
        p.add_argument("id", help="study id")
        if name == "results":
            p.add_argument("--out", help="write the document to this file")
        _add_api_flags(p)
        p.set_defaults(func=func)

    p = sub.add_parser("replay", help="print, plot, rebuild or re-publish an archived study")
    p.add_argument("archive_file", type=Path, metavar="FILE.mcap")
    p.add_argument("--plot", type=Path, metavar="DIR", help="write the standard plots to DIR")
    p.add_argument("--json", action="store_true", help="print the rebuilt results document")
    p.add_argument("--publish", action="store_true",
                   help="re-publish the chunk results on the zenoh results keys")
    p.add_argument("--speed", type=float, default=None,
                   help="pace of --publish relative to the original (default 1: original pace; "
                        "inf: back to back)")
    _add_bus_flags(p, connect=True, workers=False, chunks=False)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("plot", help="standard plots of a results document or an archive")
    p.add_argument("source", type=Path, metavar="RESULTS.json|FILE.mcap")
    p.add_argument("--out", default="out", help="output directory (default ./out)")
    p.add_argument("--quantity", action="append", help="only this plot (repeatable)")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("paper", help="reproduce the paper's figures and tables with a report")
    p.add_argument("--out", default="paper", help="output directory (default ./paper)")
    p.add_argument("--count", type=int, default=800,
                   help="log-spaced frequencies from 50 to 3000 Hz per variant (default 800)")
    p.add_argument("--archive", type=Path, help="archive directory (env RAILSWEEP_ARCHIVE)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_bus_flags(p)
    p.set_defaults(func=cmd_paper)
    return parser


def _run_command(args: argparse.Namespace) -> int:
    """Run the subcommand, mapping the HTTP client's errors onto UsageError / CommandFailed."""
    import httpx
    import zenoh

    from services.client import ApiError, InvalidRequest
    from services.runs import StudyFailed, StudyRejected

    try:
        return int(args.func(args))
    except StudyRejected as exc:
        raise UsageError(str(exc)) from exc
    except StudyFailed as exc:
        raise CommandFailed(str(exc)) from exc
    except InvalidRequest as exc:
        fields = "; ".join(f"{e.get('field', '?')}: {e.get('message', '')}" for e in exc.errors)
        raise UsageError(f"the service refused the study: {fields or exc}") from exc
    except ApiError as exc:
        raise CommandFailed(f"the service answered {exc}") from exc
    except httpx.TransportError as exc:
        raise CommandFailed(f"cannot reach the service: {exc}") from exc
    except zenoh.ZError as exc:
        hint = ""
        if "already in use" in str(exc):
            hint = (" (is another railsweep running there? choose another endpoint with --listen "
                    "or RAILSWEEP_LISTEN)")
        raise CommandFailed(f"zenoh: {str(exc).split(' at /')[0]}{hint}") from exc


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `railsweep` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = {0: logging.WARNING, 1: logging.INFO}.get(args.verbose, logging.DEBUG)
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return _run_command(args)
    except UsageError as exc:
        sys.stderr.write(f"railsweep {args.command}: {exc}\n")
        return EXIT_USAGE
    except CommandFailed as exc:
        sys.stderr.write(f"railsweep {args.command}: {exc}\n")
        return EXIT_FAILED
    except KeyboardInterrupt:
        sys.stderr.write(f"railsweep {args.command}: interrupted\n")
        return EXIT_INTERRUPTED
