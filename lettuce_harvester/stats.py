"""Small statistics used on hot paths (the controller's step, the detector's per-blob fits)."""

from __future__ import annotations

import numpy as np


def median(values: np.ndarray) -> float:
    """The median of a non-empty 1-D array (the mean of the two middle values for an even
    count, as ``np.median``). Not ``np.median`` itself: its first call imports ``numpy.ma``
    (numpy 2), 9 ms inside the first control period that sees two heads, and each call costs
    ~0.1 ms of overhead on the small arrays of a circle fit."""
    v = np.sort(np.asarray(values, dtype=float).ravel())
    n = len(v)
    return float(v[n // 2]) if n % 2 else float(0.5 * (v[n // 2 - 1] + v[n // 2]))
