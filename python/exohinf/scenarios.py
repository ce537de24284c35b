"""The reference experiments: six setpoint tests and five gait speeds.

The paper (Figs. 3–8) shows six setpoint experiments but prints no setpoints; ``setpoint1`` …
``setpoint6`` are designed here to span single and multiple minimum-jerk steps, sinusoids of
several frequencies, a multisine and a large sit-to-stand-like motion. ``gait_veryslow`` …
``gait_veryfast`` replay the normative gait curves of Schwartz et al. (2008) (see
``exohinf/data/README.md`` for the source and the CC BY-SA 4.0 terms) as periodic C² splines.

Angles follow the model: θ1 = hip flexion (thigh forward of the downward vertical), θ2 = knee
flexion (the shank's absolute angle is θ1 − θ2); θ = (0, 0) is standing, (90°, 90°) seated.

Every scenario function returns a :class:`Scenario`; ``get(name)`` and ``names()`` list them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from typing import Callable

import numpy as np

from exohinf._errors import InputError
from exohinf._exohinf import Reference

__all__ = [
    "Scenario",
    "CADENCE_STEPS_PER_MIN",
    "GAIT_SPEEDS",
    "gait_cycle",
    "setpoint1",
    "setpoint2",
    "setpoint3",
    "setpoint4",
    "setpoint5",
    "setpoint6",
    "gait_veryslow",
    "gait_slow",
    "gait_free",
    "gait_fast",
    "gait_veryfast",
    "get",
    "names",
]

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Scenario:
    """A named experiment: the reference, how long to run it [s] and what it tests."""

    name: str
    reference: Reference
    duration: float
    description: str

    @property
    def x0(self) -> np.ndarray:
        """The reference state [θ1, θ̇1, θ2, θ̇2] at t = 0 (the default initial plant state)."""
        q, dq, _ = self.reference.evaluate(0.0)
        return np.array([q[0], dq[0], q[1], dq[1]])


def _doc(f: Callable[[], Scenario]) -> str:
    """The docstring of a scenario function on one line (its description)."""
    return " ".join((f.__doc__ or "").split())


def _steps(q0_deg: tuple[float, float], moves: list[tuple[float, float, tuple[float, float]]]) -> Reference:
    """Minimum-jerk moves given as (t_start [s], duration [s], (hip, knee) target [deg])."""
    t_start = [m[0] for m in moves]
    duration = [m[1] for m in moves]
    targets = np.array([m[2] for m in moves], dtype=float) * DEG
    return Reference.min_jerk_steps(np.array(q0_deg) * DEG, t_start, duration, targets)


def setpoint1() -> Scenario:
    """Single step: from standing (0°, 0°), one minimum-jerk move at t = 0.5 s over 1.0 s to
    hip 30°, knee 45°, then held; 4 s. Tests the transient and the static hold against
    gravity."""
    return Scenario("setpoint1", _steps((0.0, 0.0), [(0.5, 1.0, (30.0, 45.0))]), 4.0, _doc(setpoint1))


def setpoint2() -> Scenario:
    """Multiple steps: (0°, 0°) → (20°, 30°) at 0.5 s → (45°, 60°) at 2.0 s → (10°, 20°) at
    3.5 s → (0°, 0°) at 5.0 s, each a 0.8 s minimum-jerk move; 7 s. Tests tracking across
    operating points (the linearization moves with the state)."""
    moves = [(0.5, 0.8, (20.0, 30.0)), (2.0, 0.8, (45.0, 60.0)), (3.5, 0.8, (10.0, 20.0)), (5.0, 0.8, (0.0, 0.0))]
    return Scenario("setpoint2", _steps((0.0, 0.0), moves), 7.0, _doc(setpoint2))


def setpoint3() -> Scenario:
    """Slow sinusoids, 0.5 Hz: hip 20° ± 20°, knee 30° ± 25° lagging the hip by 90°; 6 s
    (three periods). Starts on the reference with its (non-zero) velocity."""
    ref = Reference.sinusoid(
        np.array([20.0, 25.0]) * DEG, 0.5, phase=np.array([0.0, -math.pi / 2]), offset=np.array([20.0, 30.0]) * DEG
    )
    return Scenario("setpoint3", ref, 6.0, _doc(setpoint3))


def setpoint4() -> Scenario:
    """Fast sinusoids, 1.5 Hz: hip 15° ± 15°, knee 30° ± 20° lagging by 90°; 4 s. Near the
    cadence of brisk walking, where Coriolis and inertial coupling matter."""
    ref = Reference.sinusoid(
        np.array([15.0, 20.0]) * DEG, 1.5, phase=np.array([0.0, -math.pi / 2]), offset=np.array([15.0, 30.0]) * DEG
    )
    return Scenario("setpoint4", ref, 4.0, _doc(setpoint4))


def setpoint5() -> Scenario:
    """Multisine: hip 20° + 10° sin(2π·0.3t) + 6° sin(2π·0.9t + 1) + 3° sin(2π·2.1t + 2), knee
    35° + 12° sin(2π·0.4t + 0.5) + 7° sin(2π·1.1t + 1.5) + 3° sin(2π·2.7t + 0.3); 10 s.
    Broadband excitation, incommensurate frequencies."""
    hip = np.array([[10.0 * DEG, 0.3, 0.0], [6.0 * DEG, 0.9, 1.0], [3.0 * DEG, 2.1, 2.0]])
    knee = np.array([[12.0 * DEG, 0.4, 0.5], [7.0 * DEG, 1.1, 1.5], [3.0 * DEG, 2.7, 0.3]])
    ref = Reference.multisine(np.array([20.0, 35.0]) * DEG, hip=hip, knee=knee)
    return Scenario("setpoint5", ref, 10.0, _doc(setpoint5))


def setpoint6() -> Scenario:
    """Sit-to-stand-like motion: from seated (hip 90°, knee 90°: thigh horizontal, shank
    vertical), held 0.5 s, one 2.5 s minimum-jerk move to standing (0°, 0°), held; 5 s. The
    largest excursion, through the full range of the gravity torque."""
    return Scenario("setpoint6", _steps((90.0, 90.0), [(0.5, 2.5, (0.0, 0.0))]), 5.0, _doc(setpoint6))


#: The speed classes of the data file, lowest first.
GAIT_SPEEDS = ("VerySlow", "Slow", "Free", "Fast", "VeryFast")

#: Assumed cadences [steps/min] (not in the data): slow to brisk adult walking around a
#: preferred cadence of about 110 steps/min (adults' self-selected cadence is typically 100–120
#: steps/min). Stride duration = 120 / cadence: 1.50, 1.26, 1.09, 0.96, 0.86 s. The curve shapes
#: are children's (the data's population) played at adult cadences, since the default model is
#: an adult.
CADENCE_STEPS_PER_MIN = {"VerySlow": 80.0, "Slow": 95.0, "Free": 110.0, "Fast": 125.0, "VeryFast": 140.0}


def gait_cycle(speed: str) -> tuple[np.ndarray, np.ndarray]:
    """The mean curves of one speed class: gait-cycle fraction (51,) in [0, 1] and
    q (51, 2) = [hip flexion, knee flexion] in radians, the 0 % and 100 % samples both set to
    their mean so that the cycle closes."""
    if speed not in GAIT_SPEEDS:
        raise InputError(f"speed must be one of {GAIT_SPEEDS}, got {speed!r}")
    source = resources.files("exohinf") / "data" / "schwartz2008_sagittal_gait.csv"
    with resources.as_file(source) as path:
        table = np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")
    rows = table[table["speed"] == speed]
    rows = rows[np.argsort(rows["gait_cycle_percent"])]
    q = np.column_stack([rows["hip_flexion_mean_deg"], rows["knee_flexion_mean_deg"]]) * DEG
    q[0] = q[-1] = 0.5 * (q[0] + q[-1])
    return rows["gait_cycle_percent"] / 100.0, q


def _gait(speed: str, strides: int) -> Scenario:
    stride = 120.0 / CADENCE_STEPS_PER_MIN[speed]
    phase, q = gait_cycle(speed)
    ref = Reference.from_samples(phase * stride, q, periodic=True)
    description = (
        f"Normative gait ({speed}, Schwartz et al. 2008): hip and knee flexion as a periodic C² "
        f"spline, stride {stride:.3f} s (cadence {CADENCE_STEPS_PER_MIN[speed]:g} steps/min, "
        f"assumed), {strides} strides from initial contact."
    )
    return Scenario(f"gait_{speed.lower()}", ref, strides * stride, description)


def gait_veryslow(strides: int = 5) -> Scenario:
    """Very slow gait: stride 1.50 s (80 steps/min), ``strides`` strides."""
    return _gait("VerySlow", strides)


def gait_slow(strides: int = 5) -> Scenario:
    """Slow gait: stride 1.26 s (95 steps/min), ``strides`` strides."""
    return _gait("Slow", strides)


def gait_free(strides: int = 5) -> Scenario:
    """Free (self-selected) speed gait: stride 1.09 s (110 steps/min), ``strides`` strides."""
    return _gait("Free", strides)


def gait_fast(strides: int = 5) -> Scenario:
    """Fast gait: stride 0.96 s (125 steps/min), ``strides`` strides."""
    return _gait("Fast", strides)


def gait_veryfast(strides: int = 5) -> Scenario:
    """Very fast gait: stride 0.86 s (140 steps/min), ``strides`` strides."""
    return _gait("VeryFast", strides)


_REGISTRY: dict[str, Callable[[], Scenario]] = {
    f.__name__: f
    for f in (
        setpoint1,
        setpoint2,
        setpoint3,
        setpoint4,
        setpoint5,
        setpoint6,
        gait_veryslow,
        gait_slow,
        gait_free,
        gait_fast,
        gait_veryfast,
    )
}


def names() -> list[str]:
    """The scenario names, setpoints first."""
    return list(_REGISTRY)


def get(name: str) -> Scenario:
    """The scenario called ``name`` (see :func:`names`)."""
    try:
        return _REGISTRY[name]()
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; known: {', '.join(_REGISTRY)}") from None
