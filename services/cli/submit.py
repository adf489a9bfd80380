"""`railsweep submit`: studies sent with content-derived Idempotency-Keys, then followed."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from schemas.status import FINAL_STATES
from services.cli.terminal import ProgressBar, print_summary, say
from services.ids import idempotency_key, safe_name


def submit_batch(client: Any, docs: Sequence[tuple[str, dict[str, Any]]], *, wait: bool,
                 out_dir: Path | None, progress: bool = True, plot: bool = True) -> bool:
    """Submit each document with its content-derived Idempotency-Key; optionally wait and download.

    A rerun of the same batch returns the studies already created instead of creating new ones.
    With `wait`, each study's results, archive and (with `plot`) standard plots go to `out_dir`
    named after the study, and its summary is printed.
    Returns True when every study was accepted (and, with `wait`, finished `done`).
    """
    submitted: list[tuple[str, str, dict[str, Any]]] = []  # (source, name, status)
    for source, doc in docs:
        key = idempotency_key(doc)
        status, existed = client.submit_or_find(doc, idempotency_key=key)
        name = safe_name(doc.get("name"), Path(source.split(":")[0]).stem)
        submitted.append((source, name, status))
        if existed:
            say(f"exists {source}: id {status['id']} ({status['status']}, "
                f"{status.get('chunks_done', 0)}/{status.get('chunks_total', '?')} chunks, "
                f"key {key[:12]}): not submitted again")
        else:
            say(f"submitted {source}: id {status['id']} ({status.get('chunks_total', '?')} "
                f"chunks, key {key[:12]})")
    if not wait:
        return True
    ids = [status["id"] for _, _, status in submitted]
    final = wait_for_remote(client, ids, progress=progress)
    out = out_dir or Path("out")
    out.mkdir(parents=True, exist_ok=True)
    ok = True
    used: set[str] = set()
    for (_source, name, _), study_id in zip(submitted, ids, strict=True):
        status = final[study_id]
        stem = name if name not in used else f"{name}-{study_id}"
        used.add(stem)
        if status["status"] != "done":
            ok = False
            say(f"study {study_id} ({name}) {status['status']}: {status.get('error') or ''}")
            continue
        results_path = out / f"{stem}.json"
        doc = client.results(study_id)
        results_path.write_text(json.dumps(doc), encoding="utf-8")
        archive_path = out / f"{stem}.mcap"
        client.download_archive(study_id, archive_path)
        if plot:
            from services.results.plots import write_standard_plots  # matplotlib: only now

            plots = write_standard_plots(doc, out, prefix=f"{stem}-")
        else:
            plots = []
        print_summary(doc)
        say(f"study {study_id} ({name}) done: results {results_path}, archive {archive_path}"
            + (f", {len(plots)} plots {out / (stem + '-*.png')}" if plots else ""))
    return ok


def wait_for_remote(client: Any, ids: Sequence[str], *, progress: bool = True
                    ) -> dict[str, dict[str, Any]]:
    """Follow each study's event stream until it is final, with one progress bar over all.

    Streams are read one study at a time (the others keep computing meanwhile); each progress or
    chunk event updates that study's chunk count.
    """
    statuses = {i: client.get_retrying(i) for i in ids}  # rides out a service restart

    def total(key: str) -> int:
        return sum(int(s.get(key) or 0) for s in statuses.values())

    bar = ProgressBar(total("chunks_total"), label=f"{len(ids)} studies") if progress else None
    try:
        for study_id in ids:
            if statuses[study_id]["status"] not in FINAL_STATES:
                for event in client.events(study_id):
                    if event.event not in ("progress", "chunk"):
                        continue
                    done = event.json().get("chunks_done")
                    if isinstance(done, int):
                        statuses[study_id] = {**statuses[study_id], "chunks_done": done}
                    if bar is not None:
                        bar.update(total("chunks_done"), total("chunks_total"))
            statuses[study_id] = client.get_retrying(study_id)
            if bar is not None:
                bar.update(total("chunks_done"), total("chunks_total"))
        return statuses
    finally:
        if bar is not None:
            bar.close()
