"""A worker told to stop ends its fetch thread quietly, whatever its query was doing."""

import threading
import time
from collections.abc import Callable

from schemas.keys import Keys
from services.bus.sessions import open_session
from services.local import STOP_TIMEOUT_S
from services.settings import Settings
from services.worker import QUERY_TIMEOUT_S, Worker


def test_a_work_query_started_just_after_stop_is_a_stop_not_a_thread_crash(
        bus_settings: Callable[..., Settings]) -> None:
    """stop() cancels the worker's query token; zenoh refuses a query begun after that with
    'Query was cancelled'. The fetch thread must read that as the stop it is (it used to die
    with the exception: a traceback on every such stop, a failed test under pytest)."""
    settings = bus_settings()
    worker = Worker(settings, warm=False)
    with open_session("peer", listen=settings.listen) as session:
        worker.stop()
        assert worker._ask(session, b"a work request") == (None, None)


class _MissedCancel(Worker):
    """A worker whose stop() does not reach its pending work query, which then runs on to its
    timeout, QUERY_TIMEOUT_S. (A suspect for a served worker that once did not stop within
    STOP_TIMEOUT_S of SIGTERM: a query begun as the token was cancelled.)"""

    def stop(self) -> None:
        self.stop_event.set()
        with self._local_cond:
            self._local_cond.notify_all()


def test_a_stopped_worker_leaves_in_time_even_if_its_work_query_is_not_cancelled(
        bus_settings: Callable[..., Settings]) -> None:
    settings = bus_settings()
    held: list[object] = []
    arrived = threading.Event()

    def hold(query: object) -> None:  # a coordinator that never answers
        held.append(query)
        arrived.set()

    with open_session("peer", listen=settings.listen) as router:
        queryable = router.declare_queryable(Keys(settings.namespace).work, hold)
        worker = _MissedCancel(settings, warm=False)
        thread = threading.Thread(target=worker.run, daemon=True)
        thread.start()
        assert arrived.wait(30), "the worker never asked for work"
        t0 = time.monotonic()
        worker.stop()
        thread.join(STOP_TIMEOUT_S)
        assert not thread.is_alive(), "a parent would have killed this worker"
        assert time.monotonic() - t0 < QUERY_TIMEOUT_S  # it did not wait the query out
        deadline = time.monotonic() + 5.0  # and its fetch thread ended with the session
        name = f"worker-fetch-{worker.worker_id}"
        while any(t.name == name for t in threading.enumerate()):
            assert time.monotonic() < deadline, "the fetch thread outlived its session"
            time.sleep(0.05)  # another thread is ending: nothing to await
        queryable.undeclare()
