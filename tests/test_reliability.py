"""Reliability round 2 (issue 14): what an adversarial run broke, each kept fixed on real processes.

Every test runs `railsweep serve` (and, where needed, `railsweep worker` or a raw zenoh session
playing an attacker on the bus) on ephemeral 127.0.0.1 ports, and reads archives back with the mcap
library.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.faults import (
    Cluster,
    poll_until,
    study_doc,
    wait_final,
)

pytestmark = pytest.mark.slow


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    c = Cluster(tmp_path)
    try:
        yield c
    finally:
        c.close()


# --------------------------------------------------------------------------- 1: one owner


def test_a_second_serve_on_the_same_archive_exits_2_naming_the_directory_and_the_owner(
        cluster: Cluster, tmp_path: Path) -> None:
    owner = cluster.serve("owner", connect=False)
    second = cluster.serve("second", connect=True, wait=False)
    code = second.proc.popen.wait(timeout=60)
    text = second.proc.log_text()
    assert code == 2, text[-2000:]
    assert str(cluster.archive.resolve()) in text and f"process {owner.proc.pid}" in text, text
    assert owner.proc.running()
    with owner.http() as http:
        assert http.get("/healthz").status_code == 200
    # the kernel drops the lock with its owner (SIGKILL included): the next serve starts
    owner.proc.kill()
    third = cluster.serve("third", connect=False)
    with third.http() as http:
        assert http.get("/readyz").status_code == 200


def test_the_directory_owner_keeps_every_result_of_its_study(cluster: Cluster) -> None:
    """Issue 14's reproducer: a second serve started mid-study must not touch the archive."""
    from services.archive.reader import archive_path, read_archive

    owner = cluster.serve("owner", connect=False, workers=1)
    doc = study_doc("owned", chunks_per_variant=6)
    with owner.http() as http:
        study = http.post("/v1/studies", json=doc).json()
        poll_until(lambda: http.get(f"/v1/studies/{study['id']}").json()["chunks_done"] >= 2,
                   60, "two chunks done")
    intruder = cluster.serve("intruder", connect=True, wait=False)
    assert intruder.proc.popen.wait(timeout=60) == 2
    assert wait_final(owner.url, study["id"])["status"] == "done"
    with owner.http() as http:
        document = http.get(f"/v1/studies/{study['id']}/results").json()
    assert document["study"]["complete"] is True
    archived = read_archive(archive_path(cluster.archive, study["id"]))
    assert archived.complete and len(archived.chunks) == study["chunks_total"]
    assert re.search(r"in use by process \d+", intruder.proc.log_text())
