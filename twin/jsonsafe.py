"""Values as strict JSON carries them (the ``--json`` contract and the API's bodies)."""

from __future__ import annotations

import math

import numpy as np


def json_safe(x):
    """A copy with plain Python numbers and lists for numpy ones, and None for NaN and
    infinities (a poorly identified parameter's interval can overflow; a step without
    spread has an infinite significance)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x
