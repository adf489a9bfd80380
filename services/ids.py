"""Names derived from content: Idempotency-Keys of study documents, file-name-safe names."""

from __future__ import annotations

import re
from typing import Any

from schemas.variant import json_sha256


def idempotency_key(doc: Any) -> str:
    """The content-derived Idempotency-Key of a study document: sha256 of its canonical JSON."""
    return json_sha256(doc)


def safe_name(name: str | None, fallback: str = "study") -> str:
    """A file-name-safe form of a study name."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", name or "").strip("._")
    return cleaned or fallback
