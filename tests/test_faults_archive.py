"""Archive directory faults: unwritable or full gives a clear error, never silent loss.

The service runs as `railsweep serve` with its embedded router; the faults are made by the kernel,
not by patching: an unwritable directory is mode 0555 with the process's CAP_DAC_OVERRIDE dropped
(`setpriv`, capabilities(7): root would otherwise write anyway), and a full disk is RLIMIT_FSIZE
(`prlimit --fsize`, setrlimit(2)): writes past the limit fail with EFBIG, as ENOSPC would.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.faults import (
    FINAL,
    Cluster,
    poll_until,
    status_of,
    study_doc,
)

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("setpriv") is None or shutil.which("prlimit") is None,
                       reason="needs util-linux setpriv and prlimit"),
]

_CAPS = "-dac_override,-dac_read_search"
# root without these capabilities obeys file modes like any user (others obey them anyway)
NO_DAC = ["setpriv", "--bounding-set", _CAPS, "--inh-caps", _CAPS] if os.geteuid() == 0 else []
FSIZE_LIMIT = 100_000  # bytes: the study record and a few chunks fit, the whole study does not


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    try:
        with Cluster(tmp_path) as c:
            yield c
    finally:
        for d in tmp_path.rglob("*"):
            if d.is_dir():
                d.chmod(0o755)


def _read_only_dir(cluster: Cluster) -> Path:
    ro = cluster.tmp / "read-only"
    ro.mkdir()
    ro.chmod(0o555)
    return ro


def test_unwritable_archive_dir_at_start_stops_the_service_naming_the_path(
        cluster: Cluster) -> None:
    archive = _read_only_dir(cluster) / "archive"
    server = cluster.serve(connect=False, prefix=NO_DAC, archive=archive, wait=False)
    assert server.proc.popen.wait(timeout=60) != 0
    log = server.proc.log_text()
    assert str(archive) in log and "Permission denied" in log


def test_unwritable_archive_dir_refuses_the_study_naming_the_directory(
        cluster: Cluster) -> None:
    archive = _read_only_dir(cluster)
    server = cluster.serve(connect=False, prefix=NO_DAC, archive=archive)
    with server.http() as http:
        response = http.post("/v1/studies", json=study_doc("nowhere to write"))
    assert response.status_code in (503, 507), response.text
    assert response.headers["content-type"] == "application/problem+json"
    detail = response.json()["detail"]
    assert str(archive) in detail and "Permission denied" in detail
    # a new connection, in case the server closed the one that carried an error
    with server.http() as http:
        assert http.get("/v1/studies").json()["count"] == 0  # nothing half-accepted
        assert http.get("/healthz").status_code == 200  # and the service still answers


def test_full_disk_mid_study_fails_the_study_with_the_reason(cluster: Cluster) -> None:
    server = cluster.serve(connect=False, prefix=["prlimit", f"--fsize={FSIZE_LIMIT}"])
    cluster.worker("worker")  # not under the limit: only the service's disk is full
    with server.http() as http:
        response = http.post("/v1/studies", json=study_doc("disk full", chunks_per_variant=4))
        assert response.status_code == 202, response.text
        study_id = response.json()["id"]

        def settled() -> dict[str, object] | None:
            st = status_of(http, study_id)
            stuck = st["status"] == "running" and st["chunks_done"] == st["chunks_total"]
            return st if st["status"] in FINAL or stuck else None

        status = poll_until(settled, 60, "the study to settle")
    assert status["status"] == "failed", status
    assert "File too large" in str(status["error"]) or "archive" in str(status["error"])
    assert os.path.getsize(cluster.archive / f"{study_id}.mcap") <= FSIZE_LIMIT
