"""A railsweep worker: pulls leased chunks from the coordinator, solves them, publishes results.

Pull loop: `get` on ``railsweep/<ns>/work/next`` with a WorkRequest; the coordinator answers with
one ChunkTask (or holds the query while it has no work, then answers IdleReply). The worker solves
the task with `core.solver.solve` on the variant's `to_core()` and puts a ChunkResult (arrays, or
the solver's error message) on the chunk's result key with congestion control BLOCK. A liveliness
token ``railsweep/<ns>/workers/<id>`` announces the worker; malformed replies are logged and
dropped.

Fault injection (tests and drills): a worker started with the environment variable
``RAILSWEEP_WORKER_FAULT`` set to a message raises ``InjectedFault(<message>)`` for every chunk
instead of solving it, so the coordinator's retry-then-fail path can be exercised through real
workers; with ``RAILSWEEP_WORKER_NAN=1`` it solves, then overwrites the point receptance with NaN,
so the non-finite path (the chunk fails with the reason) can be.

A result echoes its task's `lease_token` (the coordinator drops results without it) and is checked
for non-finite values first (`schemas.chunk_check.non_finite`): a solver that yields NaN or
infinity the exact model does not explain reports an error instead of arrays.

Over 400 lines on purpose: the pull loop, its liveliness token, cancel notices, waits for a router
or coordinator and the compute-and-publish step are one state machine of one process.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
import uuid
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from core.errors import ServiceError
from schemas.chunk_check import compact, non_finite
from schemas.keys import Keys
from schemas.messages import (
    CancelNotice,
    ChunkResult,
    ChunkTask,
    IdleReply,
    MalformedMessage,
    WorkRequest,
    decode_message,
)
from services.bus.sessions import open_session, put
from services.settings import Settings, configure_logging

log = logging.getLogger(__name__)

FAULT_ENV = "RAILSWEEP_WORKER_FAULT"
NAN_ENV = "RAILSWEEP_WORKER_NAN"
QUERY_TIMEOUT_S = 15.0  # longer than the coordinator's long-poll hold (coordinator.HOLD_S)
#: How long a stopping worker waits for its fetch thread before it closes its session, which ends
#: a work query still pending at once. A query the cancellation did not reach would otherwise run
#: on to QUERY_TIMEOUT_S, longer than a parent gives a stopping worker (local.STOP_TIMEOUT_S).
FETCH_JOIN_S = 2.0
DEFAULT_CAPACITY = 2  # chunks held at once: one computing, one fetched ahead (hides the round trip)
BACKOFF_S = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)  # waits between attempts to reach the coordinator
WAIT_NOTICE_S = 5.0  # how often a waiting worker says whom it is waiting for
WAIT_GRACE_S = 2.0  # waiting shorter than this is not reported (a router starting alongside)


class InjectedFault(ServiceError):
    """The failure injected by RAILSWEEP_WORKER_FAULT (see the module docstring)."""


def new_worker_id() -> str:
    """A unique, key-safe worker id: host-pid-random."""
    host = "".join(c if c.isalnum() or c in "-_" else "-" for c in socket.gethostname())[:40]
    return f"{host or 'host'}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


#: Validated variants kept by content hash: every chunk of a variant carries the same document,
#: and validating it (its whole frequency grid and content hash) costs O(frequencies) per chunk,
#: 2 ms at 100,000 frequencies.
VARIANT_CACHE = 8
_variants: OrderedDict[str, tuple[dict[str, Any], Any]] = OrderedDict()
_variants_lock = threading.Lock()


def task_variant(task: ChunkTask) -> Any:
    """The task's schemas.variant.Variant, validated once per distinct document: a document
    equal (==) to one validated under the same content hash is that variant. (Python's == takes
    1, 1.0 and True for one value, so such respellings of a cached document are not refused
    again; they name the same numbers.)"""
    from schemas.variant import Variant

    key = task.variant.get("content_hash")
    if isinstance(key, str):
        with _variants_lock:
            hit = _variants.get(key)
            if hit is not None and hit[0] == task.variant:  # same hash, same document
                _variants.move_to_end(key)
                return hit[1]
    variant = Variant.model_validate(task.variant)
    if isinstance(key, str):
        with _variants_lock:
            _variants[key] = (task.variant, variant)
            while len(_variants) > VARIANT_CACHE:
                _variants.popitem(last=False)
    return variant


def compute(task: ChunkTask) -> dict[str, np.ndarray]:
    """Solve one chunk: every output array of `core.solver.solve` for the task's variant, as
    sent (schemas.chunk_check.compact: the EN 15461 receptances as |u|^2)."""
    from core.solver import solve

    fault = os.environ.get(FAULT_ENV)
    if fault:
        raise InjectedFault(fault)
    variant = task_variant(task)
    track, z_force, transfer_z = variant.to_core()
    forces = bool(task.options.get("forces", variant.outputs.forces))
    response = solve(track, task.frequency_hz, z_force=z_force, transfer_z=transfer_z,
                     forces=forces)
    arrays = compact(response.arrays())
    if os.environ.get(NAN_ENV):
        arrays["point_receptance"] = np.full_like(arrays["point_receptance"], np.nan)
    return arrays


def warm_up() -> float:
    """Import the solver and run it once on a tiny track (loads compiled kernels); seconds taken.

    Done before a worker announces itself, so its first real chunk is not slowed by start-up.
    """
    t0 = time.perf_counter()
    from core.numerics import compiled

    compiled.on_compile(lambda: log.warning(
        "worker (pid %d): compiling the solver's kernels, first run only (20-40 s of CPU once "
        "per machine; `railsweep warmup` does it ahead)", os.getpid()))
    from core.params import Absorber, Track
    from core.solver import solve
    from schemas.variant import Variant  # noqa: F401 - imported for its start-up cost

    solve(Track(sleepers_each_side=4, absorber=Absorber()), [100.0, 1000.0], z_force=0.3,
          transfer_z=(0.6,))
    return time.perf_counter() - t0


class _WaitNotice:
    """Says what a worker waits for: after `grace` s of waiting, then every `every` s."""

    def __init__(self, message: str, every: float = WAIT_NOTICE_S,
                 grace: float = WAIT_GRACE_S) -> None:
        self.message = message
        self.every = every
        self.grace = grace
        self._since: float | None = None
        self._next = 0.0
        self._told = False  # a notice was logged during this wait

    def tick(self) -> None:
        now = time.monotonic()
        if self._since is None:
            self._since = now
            self._next = now + self.grace  # a router starting alongside is not news
        if now >= self._next:
            waited = now - self._since
            log.warning("%s%s", self.message, f" ({waited:.0f} s so far)" if waited >= 1 else "")
            self._next = now + self.every
            self._told = True

    def done(self, message: str) -> None:
        """The wait is over: say so if the wait was reported (a short wait stays quiet)."""
        if self._since is not None and self._told:
            log.warning("%s after %.0f s", message, time.monotonic() - self._since)
        self._since = None
        self._next = 0.0
        self._told = False


def _error_text(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__


class Worker:
    """One worker's pull loop over a zenoh client session (run it in a process or a thread).

    A fetch thread keeps up to `capacity` chunks (the one computing included) and reports them in
    each WorkRequest's `held`; the calling thread computes them in order.
    """

    def __init__(self, settings: Settings, *, worker_id: str | None = None, burst: bool = False,
                 compute_fn: Callable[[ChunkTask], dict[str, np.ndarray]] = compute,
                 warm: bool = True, capacity: int = DEFAULT_CAPACITY) -> None:
        self.settings = settings
        self.keys = Keys(settings.namespace)
        self.worker_id = worker_id or new_worker_id()
        self.burst = burst
        self.stop_event = threading.Event()
        self._cancel_get = zenoh.CancellationToken()
        self.chunks_done = 0
        self.dropped = 0  # malformed or unexpected messages logged and dropped
        self._compute = compute_fn
        self._warm = warm
        if capacity < 1:
            raise ValueError(f"worker capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self._local: deque[ChunkTask] = deque()
        self._computing: str | None = None
        self._local_cond = threading.Condition(threading.RLock())
        self._fetch_done = False
        self._cancelled: set[str] = set()
        self._cancel_lock = threading.Condition()
        self.control_messages = 0  # messages seen on the cancel key, valid or not

    def stop(self) -> None:
        """Ask the loop to end after the current chunk; a pending work request is interrupted.

        Chunks fetched but not started are abandoned: the coordinator requeues them when this
        worker's liveliness token goes.
        """
        self.stop_event.set()
        self._cancel_get.cancel()
        with self._local_cond:  # reentrant: safe from a signal handler in the main thread
            self._local_cond.notify_all()

    def run(self) -> int:
        """Pull and solve chunks until stopped (or, in burst mode, until no work is left).

        Returns the number of chunks this worker computed.
        """
        if self._warm:
            try:
                log.info("worker %s warmed up in %.2f s", self.worker_id, warm_up())
            except ValueError as exc:  # a broken solver shows up again, per chunk, as errors
                log.warning("worker %s: warm-up solve failed: %s", self.worker_id, exc)
        session = self._open()
        if session is None:
            return self.chunks_done
        with session:
            cancel_sub = session.declare_subscriber(self.keys.cancel())
            # declared after the subscriber: whoever sees the token can already cancel
            token = session.liveliness().declare_token(self.keys.worker(self.worker_id))
            listener = threading.Thread(target=self._listen_cancel, args=(cancel_sub,),
                                        name=f"worker-cancel-{self.worker_id}", daemon=True)
            listener.start()
            log.info("worker %s ready on %s", self.worker_id, self.keys.prefix)
            try:
                self._loop(session)
            finally:
                cancel_sub.undeclare()
                token.undeclare()
                listener.join(timeout=2.0)
        log.info("worker %s stopped after %d chunks", self.worker_id, self.chunks_done)
        return self.chunks_done

    # ----- internals

    def _open(self) -> zenoh.Session | None:
        endpoints = self.settings.worker_endpoints()
        waiting = _WaitNotice(f"worker {self.worker_id}: waiting for the zenoh router at "
                              f"{','.join(endpoints)} (set it with --connect or "
                              "RAILSWEEP_CONNECT)")
        for attempt in range(10_000):
            try:
                session = open_session("client", connect=endpoints,
                                       base=self.settings.zenoh_config)
            except zenoh.ZError as exc:
                if self.burst and attempt >= 5:
                    log.error("worker %s: cannot reach %s: %s", self.worker_id, endpoints, exc)
                    return None
                wait = BACKOFF_S[min(attempt, len(BACKOFF_S) - 1)]
                log.debug("worker %s: router %s not reachable (%s), retrying in %.2f s",
                          self.worker_id, endpoints, str(exc).split(" at /")[0], wait)
                waiting.tick()
                if self.stop_event.wait(wait):
                    return None
            else:
                waiting.done(f"worker {self.worker_id}: connected to {','.join(endpoints)}")
                return session
        return None

    def _listen_cancel(self, sub: zenoh.Subscriber) -> None:
        for sample in sub:
            with self._cancel_lock:
                self.control_messages += 1
                try:
                    notice = CancelNotice.from_bytes(sample.payload.to_bytes())
                except MalformedMessage as exc:
                    log.warning("worker %s: dropped malformed cancel notice on %s: %s",
                                self.worker_id, sample.key_expr, exc)
                    self.dropped += 1
                else:
                    self._cancelled.add(notice.study_id)
                self._cancel_lock.notify_all()

    def wait_control(self, count: int, timeout: float) -> bool:
        """Block until `count` messages arrived on the cancel key (or timeout); True if so."""
        with self._cancel_lock:
            return self._cancel_lock.wait_for(lambda: self.control_messages >= count, timeout)

    def _is_cancelled(self, study_id: str) -> bool:
        with self._cancel_lock:
            return study_id in self._cancelled

    def _loop(self, session: zenoh.Session) -> None:
        """Compute local tasks in order while the fetch thread keeps up to `capacity` of them."""
        self._fetch_done = False
        fetcher = threading.Thread(target=self._fetch, args=(session,),
                                   name=f"worker-fetch-{self.worker_id}", daemon=True)
        fetcher.start()
        try:
            while True:
                with self._local_cond:
                    self._local_cond.wait_for(lambda: bool(self._local) or self._fetch_done
                                              or self.stop_event.is_set())
                    if self.stop_event.is_set() or not self._local:
                        return
                    task = self._local.popleft()
                    self._computing = task.chunk_id
                try:
                    self._run_task(session, task)
                finally:
                    with self._local_cond:
                        self._computing = None
                        self._local_cond.notify_all()
        finally:
            self.stop()
            fetcher.join(timeout=FETCH_JOIN_S)  # then run() closes the session: see FETCH_JOIN_S

    def _held(self) -> list[str]:
        held = [t.chunk_id for t in self._local]
        return held + [self._computing] if self._computing is not None else held

    def _fetch(self, session: zenoh.Session) -> None:
        """Ask for chunks whenever this worker holds fewer than `capacity` (pull, prefetching)."""
        misses = 0
        waiting = _WaitNotice(f"worker {self.worker_id}: connected, waiting for a coordinator "
                              f"to answer on {self.keys.work} (is `railsweep serve` running "
                              f"with namespace {self.settings.namespace!r}?)")
        try:
            while not self.stop_event.is_set():
                with self._local_cond:
                    self._local_cond.wait_for(lambda: len(self._held()) < self.capacity
                                              or self.stop_event.is_set())
                    if self.stop_event.is_set():
                        return
                    held = self._held()
                request = WorkRequest(worker_id=self.worker_id, capacity=self.capacity,
                                      held=held).to_bytes()
                task, idle = self._ask(session, request)
                if task is not None or idle is not None:
                    waiting.done(f"worker {self.worker_id}: a coordinator answered")
                if task is not None:
                    misses = 0
                    with self._local_cond:
                        self._local.append(task)
                        self._local_cond.notify_all()
                    continue
                if idle is not None:
                    misses = 0
                    if self.burst:
                        return
                    continue
                # no coordinator answered: back off (bounded) instead of spinning
                if self.burst and misses >= 5:
                    return
                wait = BACKOFF_S[min(misses, len(BACKOFF_S) - 1)]
                misses += 1
                if misses >= 2:  # one unanswered query is a coordinator restarting, not news
                    waiting.tick()
                self.stop_event.wait(wait)
        finally:
            with self._local_cond:
                self._fetch_done = True
                self._local_cond.notify_all()

    def _ask(self, session: zenoh.Session,
             request: bytes) -> tuple[ChunkTask | None, IdleReply | None]:
        try:
            return self._ask_once(session, request)
        except zenoh.ZError:
            # stop() cancels the pending query, and one started just after it is refused at
            # once ("Query was cancelled"): a stop, not a failure of the fetch thread
            if self.stop_event.is_set():
                return None, None
            raise

    def _ask_once(self, session: zenoh.Session,
                  request: bytes) -> tuple[ChunkTask | None, IdleReply | None]:
        task: ChunkTask | None = None
        idle: IdleReply | None = None
        for reply in session.get(self.keys.work, payload=request, timeout=QUERY_TIMEOUT_S,
                                 cancellation_token=self._cancel_get):
            if reply.ok is None:
                log.warning("worker %s: coordinator replied with an error: %s", self.worker_id,
                            reply.err.payload.to_bytes()[:200] if reply.err else None)
                continue
            try:
                msg = decode_message(reply.ok.payload.to_bytes())
            except MalformedMessage as exc:
                log.warning("worker %s: dropped malformed work reply: %s", self.worker_id, exc)
                self.dropped += 1
                continue
            if isinstance(msg, ChunkTask) and task is None:
                task = msg
            elif isinstance(msg, IdleReply):
                idle = msg
            else:
                log.warning("worker %s: dropped unexpected %s on the work key", self.worker_id,
                            type(msg).__name__)
                self.dropped += 1
        return task, idle

    def _run_task(self, session: zenoh.Session, task: ChunkTask) -> None:
        if self._is_cancelled(task.study_id):
            log.info("worker %s: chunk %s of cancelled study %s dropped", self.worker_id,
                     task.chunk_id, task.study_id)
            return
        t0 = time.perf_counter()
        arrays: dict[str, Any] = {}
        error: str | None = None
        try:
            arrays = self._compute(task)
        except Exception as exc:  # noqa: BLE001 - any solver failure is reported, not fatal
            error = _error_text(exc)
            log.warning("worker %s: chunk %s/%s attempt %d raised %s: %s", self.worker_id,
                        task.study_id, task.chunk_id, task.attempt, type(exc).__name__, error)
        else:
            problem = non_finite(arrays, task_variant(task))
            if problem:
                error, arrays = f"the solver yielded non-finite values: {problem}", {}
                log.warning("worker %s: chunk %s/%s attempt %d: %s", self.worker_id,
                            task.study_id, task.chunk_id, task.attempt, error)
        elapsed = time.perf_counter() - t0
        if self._is_cancelled(task.study_id):
            return
        result = ChunkResult(study_id=task.study_id, chunk_id=task.chunk_id,
                             worker_id=self.worker_id, attempt=task.attempt, elapsed_s=elapsed,
                             error=error, arrays=arrays, lease_token=task.lease_token)
        put(session, self.keys.result(task.study_id, task.chunk_id), result.to_bytes())
        if error is None:
            self.chunks_done += 1
        log.info("worker %s: chunk %s/%s (%d freqs) %s in %.3f s", self.worker_id,
                 task.study_id, task.chunk_id, task.frequency_hz.size,
                 "done" if error is None else "failed", elapsed)


def _watch_parent(conn: Any, worker: Worker) -> None:
    """Stop the worker when the parent's end of the pipe closes (the parent exited or died)."""
    try:
        conn.recv()
    except (EOFError, OSError):
        pass
    worker.stop()


def process_main(settings_json: str, worker_id: str | None = None, burst: bool = False,
                 parent_conn: Any = None, log_level: int = logging.INFO,
                 env: dict[str, str] | None = None) -> None:
    """Entry of a spawned local worker process (services.local starts these)."""
    os.environ.update(env or {})
    configure_logging(log_level)
    settings = Settings.model_validate_json(settings_json)
    worker = Worker(settings, worker_id=worker_id, burst=burst)
    signal.signal(signal.SIGTERM, lambda *_: worker.stop())
    # Ctrl-C reaches the whole process group: the parent alone answers it (it stops its workers
    # through the pipe and SIGTERM), so the user reads one message, not one per worker
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_conn is not None:
        threading.Thread(target=_watch_parent, args=(parent_conn, worker), daemon=True).start()
    worker.run()


def main(settings: Settings, *, burst: bool = False) -> int:
    """`railsweep worker`: run one worker in this process until SIGINT/SIGTERM; exit code 0."""
    worker = Worker(settings, burst=burst)

    def _stop(signum: int, _frame: object) -> None:
        log.info("worker %s: signal %d, stopping", worker.worker_id, signum)
        worker.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    worker.run()
    return 0
