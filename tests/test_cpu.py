"""The import-time check of the CPU features the compiled core is built for (exohinf/_cpu.py)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from exohinf import _cpu

ALL = {name: True for name in _cpu.REQUIRED}


def test_an_x86_64_cpu_with_x86_64_v3_lacks_nothing() -> None:
    assert _cpu.missing_features("x86_64", ALL) == []
    assert _cpu.missing_features("AMD64", ALL) == []


def test_the_missing_features_are_named_in_order() -> None:
    haswell_less = {**ALL, "AVX2": False, "FMA3": False, "BMI2": False}
    assert _cpu.missing_features("x86_64", haswell_less) == ["AVX2", "FMA3", "BMI2"]


def test_a_feature_numpy_does_not_report_is_not_held_against_the_cpu() -> None:
    assert _cpu.missing_features("x86_64", {"AVX2": True}) == []
    assert _cpu.missing_features("x86_64", {}) == []


def test_other_architectures_are_not_checked() -> None:
    assert _cpu.missing_features("aarch64", {name: False for name in _cpu.REQUIRED}) == []


def test_the_check_raises_import_error_naming_the_features_and_the_remedy(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("EXOHINF_SKIP_CPU_CHECK", raising=False)
    monkeypatch.setattr(_cpu.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(_cpu, "cpu_features", lambda: {**ALL, "AVX2": False})
    with pytest.raises(ImportError, match=r"lacks AVX2: .*target-cpu=x86-64.*EXOHINF_SKIP_CPU_CHECK=1"):
        _cpu.check()
    monkeypatch.setenv("EXOHINF_SKIP_CPU_CHECK", "1")
    _cpu.check()


def test_this_machine_passes_the_check_in_a_fresh_interpreter() -> None:
    # The extension loaded here (every other test uses it), so the CPU has what it needs: the
    # check must agree, from NumPy's own detection.
    features = _cpu.cpu_features()
    assert features, "NumPy reports no CPU features"
    assert _cpu.missing_features(_cpu.platform.machine(), features) == []
    out = subprocess.run([sys.executable, "-c", "import exohinf; print(exohinf.hinf_care.__name__)"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "hinf_care"
