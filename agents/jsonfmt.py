"""The JSON format of the agents' outputs (a leaf module): strict JSON, numeric lists on one line.

>>> import numpy as np
>>> from pdilc_gym.agents.jsonfmt import dumps
>>> print(dumps({"a": [1.0, float("nan"), np.float64(2.5)], "b": np.arange(2)}), end="")
{
 "a": [1.0, null, 2.5],
 "b": [0, 1]
}
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["dumps"]


def _json_default(obj: Any):
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj) if math.isfinite(float(obj)) else None
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _clean(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    return o


def dumps(doc: Mapping[str, Any]) -> str:
    """Strict JSON (non-finite floats become null), numeric lists on one line."""
    text = json.dumps(_clean(json.loads(json.dumps(doc, default=_json_default))), indent=1, allow_nan=False)
    return re.sub(r"\[\s*((?:-?[0-9.eE+]+|null)(?:,\s*(?:-?[0-9.eE+]+|null))*)\s*\]",
                  lambda m: "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]", text) + "\n"
