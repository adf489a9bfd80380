"""A result whose arrays do not fit its chunk is dropped and the chunk handed out again.

Same shape, other frequencies: a worker that solved the wrong grid (or a stale task) must not
have its numbers filed under this chunk's frequencies.
"""

from __future__ import annotations

import numpy as np
import pytest

from schemas.keys import Keys
from schemas.study import StudyRequest
from services.bus.sessions import open_session, put
from services.worker import compute
from tests.services.test_coordinator_duplicates import STUDY, lease, result_of

pytestmark = pytest.mark.timeout(90)


def test_a_result_for_other_frequencies_of_the_same_shape_is_dropped_and_requeued(
        bus_settings, start_coordinator) -> None:
    settings = bus_settings()
    coord = start_coordinator(settings)
    keys = Keys(settings.namespace)
    status = coord.submit(StudyRequest.model_validate(STUDY))
    with open_session("client", connect=settings.listen) as ghost:
        task = lease(ghost, keys)
        arrays = compute(task)
        shifted = {**arrays, "frequency_hz": arrays["frequency_hz"] * (1 + 1e-12)}
        assert shifted["frequency_hz"].shape == task.frequency_hz.shape
        assert not np.array_equal(shifted["frequency_hz"], task.frequency_hz)
        put(ghost, keys.result(status.id, task.chunk_id), result_of(task, shifted).to_bytes())
        assert coord.wait_for(lambda c: c.stats()["results_mismatched"] >= 1, timeout=15), \
            coord.stats()
        assert coord.get(status.id).chunks_done == 0
        assert coord.stats()["results_accepted"] == 0
        # the chunk is pending again, beside the one never leased
        assert coord.stats()["chunks_pending"] == 2
