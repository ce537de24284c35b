"""The x86-64 CPU features the compiled core is built for, checked before it is loaded.

On x86-64 the extension targets x86-64-v3 (``.cargo/config.toml``: AVX2, FMA, BMI2 — every CPU
since Intel Haswell, 2013, and AMD Excavator, 2015). On a CPU without them, loading it would stop
the interpreter with an illegal instruction instead of raising; this check raises first. A build
from source for such a CPU (``RUSTFLAGS="-C target-cpu=x86-64" pip install .``) sets
``EXOHINF_SKIP_CPU_CHECK=1`` to load.
"""

from __future__ import annotations

import importlib
import os
import platform

# x86-64-v3 beyond the baseline, by NumPy's names for them.
REQUIRED = ("SSE3", "SSSE3", "SSE41", "SSE42", "POPCNT", "AVX", "AVX2", "FMA3", "F16C", "BMI", "BMI2", "LZCNT", "MOVBE")


def cpu_features() -> dict[str, bool]:
    """The CPU's features as NumPy detected them at import ({} where NumPy does not say)."""
    for module in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):  # NumPy 2, 1
        try:
            return dict(importlib.import_module(module).__cpu_features__)
        except (ImportError, AttributeError):
            continue
    return {}


def missing_features(machine: str, features: dict[str, bool]) -> list[str]:
    """The required features a CPU of architecture `machine` is known to lack."""
    if machine.lower() not in ("x86_64", "amd64"):
        return []
    return [name for name in REQUIRED if features.get(name) is False]


def check() -> None:
    """Raise ImportError on an x86-64 CPU that lacks a feature of x86-64-v3."""
    if os.environ.get("EXOHINF_SKIP_CPU_CHECK") == "1":
        return
    missing = missing_features(platform.machine(), cpu_features())
    if missing:
        raise ImportError(
            "exohinf's compiled core is built for x86-64-v3 and this CPU lacks "
            + ", ".join(missing)
            + ': build it for this CPU with RUSTFLAGS="-C target-cpu=x86-64" pip install . '
            "and set EXOHINF_SKIP_CPU_CHECK=1"
        )
