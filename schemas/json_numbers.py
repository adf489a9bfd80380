"""The one JSON form of a number that is not finite in what the API serves: `null`.

Strict JSON (RFC 8259) has no NaN or infinity, and Python's json writes them as tokens no parser
accepts (or, with allow_nan=False, refuses the whole document). Every JSON document the API
answers (results, statuses, trial events) passes through `finite_json`, so a NaN or an infinity
anywhere in it (a solver value, a fit statistic that overflowed, a constraint violation) becomes
`null` and the call answers. The only other spelling is inside the encoded arrays of chunk
events and archive records (services.archive.records): "NaN", "Infinity", "-Infinity", kept so
that those arrays round-trip bitwise; their decoder turns them back into floats.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def finite_json(value: Any) -> Any:
    """`value` with every non-finite float (Python or numpy) replaced by None, recursively
    through dicts, lists and tuples; numpy scalars and arrays become plain Python values."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return finite_json(value.tolist())
    if isinstance(value, np.generic):
        return finite_json(value.item())
    return value


def dumps(value: Any, **kwargs: Any) -> str:
    """Strict JSON text of `value`, non-finite numbers as null (never raises for them).

    Encoded as it is first (the C encoder, which refuses a non-finite float or a numpy value):
    copying a 54 MB results document through `finite_json` cost 0.45 s of its 2.2 s."""
    try:
        return json.dumps(value, allow_nan=False, **kwargs)
    except (ValueError, TypeError):
        return json.dumps(finite_json(value), allow_nan=False, **kwargs)
