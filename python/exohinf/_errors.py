"""The exception hierarchy of exohinf (raised from Rust and from the NumPy reference alike)."""

from __future__ import annotations

import numpy as np


class ExohinfError(Exception):
    """Base class of every error exohinf raises on purpose."""


class ParameterError(ExohinfError, ValueError):
    """A model parameter or a controller setting outside its allowed range."""


class InputError(ExohinfError, ValueError):
    """An array argument of the wrong shape, an unusable dtype, or a non-finite value."""


class RiccatiError(ExohinfError, np.linalg.LinAlgError):
    """The H∞ Riccati equation has no valid solution at these data.

    ``reason`` names the solver status: ``"NonFiniteInput"``, ``"NoStabilizingSolution"``,
    ``"NotPositiveDefinite"``, ``"IllConditioned"``, ``"NoConvergence"`` or
    ``"SolutionOutOfRange"`` (the solution exists but overflows float64, or lies below its normal
    range).
    """

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


class LifecycleError(ExohinfError, RuntimeError):
    """A lifecycle call out of order (``ExoController``): e.g. ``activate`` before ``configure``,
    ``configure`` while active. ``expected`` and ``found`` name the states ("unconfigured",
    "inactive", "active").
    """

    def __init__(self, message: str, expected: str, found: str) -> None:
        super().__init__(message)
        self.expected = expected
        self.found = found


class SampledDataWarning(RuntimeWarning):
    """A controller whose zero-order-hold closed loop is unstable at its sample period."""
