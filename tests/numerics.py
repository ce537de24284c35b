"""Shared helpers of the test modules."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def rel_err(actual: npt.ArrayLike, expected: npt.ArrayLike) -> float:
    """Max-norm error relative to the max-norm of ``expected``."""
    a, e = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    return float(np.max(np.abs(a - e)) / np.max(np.abs(e)))
