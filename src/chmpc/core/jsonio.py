"""Strict JSON of library results: the one converter every writer of JSON uses."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def json_ready(value: Any) -> Any:
    """``value`` for strict JSON: numpy arrays and tuples made lists, numpy scalars Python
    ones, NaN and inf made None, mapping keys made strings."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def dumps(obj: Any, **kwargs: Any) -> str:
    """Strict JSON (never NaN or Infinity) of ``obj``."""
    return json.dumps(json_ready(obj), allow_nan=False, **kwargs)
