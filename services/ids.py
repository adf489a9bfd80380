"""Ids and names derived from content: canonical JSON, Idempotency-Keys, file-name-safe names."""

from __future__ import annotations

import hashlib
import json
import re
from typing import Any


def canonical_json(doc: Any) -> bytes:
    """Canonical JSON bytes (sorted keys, no spaces, UTF-8) of a JSON-compatible value."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False).encode()


def idempotency_key(doc: Any) -> str:
    """The content-derived Idempotency-Key of a study document: sha256 of its canonical JSON."""
    return hashlib.sha256(canonical_json(doc)).hexdigest()


def safe_name(name: str | None, fallback: str = "study") -> str:
    """A file-name-safe form of a study name."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", name or "").strip("._")
    return cleaned or fallback
