"""Behaviour pins: sha256 digests of the results documents of every `examples/*.json` and of the
studies, CSVs and report of `railsweep paper --count 100`, recomputed and compared.

Each study goes through the real path (coordinator with its in-process zenoh router, workers in
threads of this process, MCAP archive, results read back) with the default chunk size, as
`railsweep run` does. A document's digest is the sha256 of its canonical JSON (sorted keys, no
spaces) with the server-generated study id blanked; report.md and the paper's CSVs are digested as
written. Only a deliberate physics change may update tests/data/results_digests.json, in its own
commit saying why:

    .venv/bin/python -m tests.test_results_digests --update
"""

from __future__ import annotations

import hashlib
import json
import sys
import tempfile
import uuid
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
DIGESTS = Path(__file__).with_name("data") / "results_digests.json"
PAPER_COUNT = 100
PAPER_FILES = ("report.md", "fig3.csv", "fig4.csv", "fig6.csv", "fig7.csv", "fig8.csv",
               "fig9.csv", "fig10.csv", "table1.csv", "table1_all_modes.csv", "table2.csv",
               "noise_reduction.csv")
WAIT_S = 600.0


def document_digest(doc: dict[str, Any]) -> str:
    """sha256 of a results document's canonical JSON, its (random) study id blanked."""
    doc = {**doc, "study": {**doc["study"], "id": None}}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def compute_digests(work_dir: Path) -> dict[str, str]:
    """Every pinned digest, computed now through coordinator, zenoh and in-process workers."""
    from schemas.study import StudyRequest
    from services.coordinator.engine import Coordinator
    from services.paper.report import analyse
    from services.paper.studies import paper_studies
    from services.settings import Settings
    from tests.support.api import free_port
    from tests.support.workers import worker_threads

    settings = Settings(listen=[f"tcp/127.0.0.1:{free_port()}"], connect=[],
                        namespace=f"digest{uuid.uuid4().hex[:8]}", workers=0,
                        archive=work_dir / "archive")
    documents: dict[str, dict[str, Any]] = {}
    with Coordinator(settings) as coord, worker_threads(settings, 2, warm=False):
        try:
            jobs = [(f"examples/{p.name}", json.loads(p.read_text(encoding="utf-8")))
                    for p in sorted(EXAMPLES.glob("*.json"))]
            jobs += [(f"paper/{s.key}", s.document) for s in paper_studies(PAPER_COUNT)]
            for key, doc in jobs:
                status = coord.submit(StudyRequest.model_validate(doc))
                status = coord.wait(status.id, timeout=WAIT_S)
                assert status.status == "done", f"{key}: {status.status} {status.error}"
                documents[key] = coord.results(status.id)
        finally:
            coord.drain()  # workers see their stop at once
    digests = {key: document_digest(doc) for key, doc in documents.items()}
    paper_dir = work_dir / "paper"
    analyse({key.split("/", 1)[1]: doc for key, doc in documents.items()
             if key.startswith("paper/")}, paper_dir, count=PAPER_COUNT)
    for name in PAPER_FILES:
        digests[f"paper/{name}"] = hashlib.sha256((paper_dir / name).read_bytes()).hexdigest()
    return digests


@pytest.fixture(scope="module")
def computed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    return compute_digests(tmp_path_factory.mktemp("digests"))


def test_results_are_bitwise_as_pinned(computed: dict[str, str]) -> None:
    pinned = json.loads(DIGESTS.read_text(encoding="utf-8"))
    changed = sorted(k for k in pinned.keys() | computed.keys()
                     if pinned.get(k) != computed.get(k))
    assert not changed, (f"changed: {changed}; if a physics change meant it, update "
                         f"{DIGESTS.name} in its own commit saying why")


def _main(argv: list[str]) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        digests = compute_digests(Path(tmp))
    text = json.dumps(digests, indent=2, sort_keys=True) + "\n"
    if "--update" in argv:
        DIGESTS.write_text(text, encoding="utf-8")
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))


