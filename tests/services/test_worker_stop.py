"""A worker told to stop ends its fetch thread quietly, whatever its query was doing."""

from collections.abc import Callable

from services.bus.sessions import open_session
from services.settings import Settings
from services.worker import Worker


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
