"""The bad-input catalogue as tests: every case of ``tests/bad_input_catalogue.py`` raises the
exception it lists with a message that says what was wrong (never a Rust panic, never a silent
NaN), the catalogue covers every public name, and the README's table is the generated one."""

from __future__ import annotations

import re

import bad_input_catalogue as catalogue
import exohinf as ex
import numpy as np
import pytest

CASES = catalogue.cases()


@pytest.mark.parametrize("case", CASES, ids=[f"{c.target}: {c.bad}" for c in CASES])
def test_bad_input_raises_a_specific_error(case: catalogue.Case) -> None:
    # A PanicException (a BaseException) would escape pytest.raises and fail the test.
    with pytest.raises(case.raises) as info:
        case.call()
    message = str(info.value)
    assert re.search(case.match, message), message
    assert type(info.value).__name__ != "PanicException"


def test_exohinf_errors_are_value_errors_or_linalg_errors() -> None:
    assert issubclass(ex.InputError, ValueError) and issubclass(ex.ParameterError, ValueError)
    assert issubclass(ex.RiccatiError, np.linalg.LinAlgError)


def test_every_public_callable_is_in_the_catalogue() -> None:
    covered = {c.target for c in CASES}
    exempt = {
        # Exceptions and a warning: raised, not called with data.
        "ExohinfError", "InputError", "LifecycleError", "ParameterError", "RiccatiError", "SampledDataWarning",
        # Read-only results (no inputs of their own).
        "RiccatiReport",
        # The comparison study's batch runner (in progress elsewhere; its jobs go through the
        # same converters and `simulate`).
        "BatchResult", "Job", "map_on_dask", "simulate_batch",
    }
    missing = sorted(set(ex.__all__) - covered - exempt)
    assert not missing, f"public names without a bad-input case: {missing}"


def test_safe_conversions_are_accepted() -> None:
    """Integer, bool, float32 and list inputs are converted; only unsafe dtypes are refused."""
    leg = ex.Exoskeleton()
    expected = leg.gravity(np.array([1.0, 0.0]))
    for q in ([1, 0], np.array([1, 0], dtype=np.int32), np.array([True, False]), np.array([1, 0], dtype=np.float32)):
        np.testing.assert_array_equal(leg.gravity(q), expected)


def test_readme_table_is_the_generated_one() -> None:
    text = catalogue.README.read_text(encoding="utf-8")
    section = catalogue.readme_section(text)
    assert section is not None, "README.md lacks the catalogue markers"
    assert section == catalogue.markdown(), "README table is stale: run python tests/bad_input_catalogue.py --write"
