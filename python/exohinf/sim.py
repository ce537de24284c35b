"""Closed-loop simulation: :func:`simulate` (one Rust call per run) and its :class:`SimResult`.

The loop runs in Rust (``exo-sim``) with the GIL released. Every sample k (t = k·dt): the joint
angles are measured with Gaussian noise (``noise_std`` per joint, seeded ChaCha8 stream) and a
delay of ``delay`` samples; the estimator, if any, turns them into x̂ (without one, x̂ is the
delayed measured state with the angle noise on θ1 and θ2, velocities exact); the controller's
torque is held over [t, t + dt) while the plant — its own :class:`~exohinf.Exoskeleton`, which
may differ from the controller's model — is integrated by RK4 with ``substeps`` steps, plus the
:class:`~exohinf.Disturbance` torque (its exact mean over the sample; noise: the current sample).
Injected faults (:class:`~exohinf.Fault`, ``faults=[...]``) act on the measured angles (dropout,
stuck sensor, spike), on the torque reaching the plant (actuator saturation, motor loss) and on the
plant (shank load, load torque); each sample the controller is told whether the measurement
arrived (the watchdog of a :class:`~exohinf.SafeController` counts the missing ones).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np
import numpy.typing as npt

from exohinf import _exohinf
from exohinf._errors import ParameterError
from exohinf._exohinf import (
    CONTROL_STATUS_NAMES,
    ESTIMATOR_STATUS_NAMES,
    FAULT_NAMES,
    SAFETY_FLAG_BITS,
    SAFETY_FLAG_NAMES,
)

__all__ = [
    "SimResult",
    "simulate",
    "CONTROL_STATUS_NAMES",
    "ESTIMATOR_STATUS_NAMES",
    "FAULT_NAMES",
    "SAFETY_FLAG_NAMES",
    "SAFETY_FLAG_BITS",
]

Array = npt.NDArray[np.float64]


class SimResult:
    """The columns of one run, one row per sample (N rows).

    Attributes (NumPy arrays): ``t`` (N,) [s]; ``x``, ``x_hat``, ``x_ref`` (N, 4) plant state,
    estimate used by the controller, reference state [θ1, θ̇1, θ2, θ̇2]; ``u`` (N, 2) controller
    torque; ``d`` (N, 2) disturbance torque applied; ``d_tilde`` (N, 4) = g(x)·d, the external
    torques mapped into ẋ = f(x) + g(x)u + d̃ (the part of the paper's d̃ due to external
    torques; model mismatch is not included); ``y`` (N, 2) the angles the estimator received
    (noisy, delayed); ``V`` (N,) the controller's Lyapunov function ½eᵀPe (0 without a P);
    ``diagnostics``: dict of (N,) arrays ``residual``, ``iterations``, ``path``,
    ``control_status`` (codes into :data:`CONTROL_STATUS_NAMES`), ``estimator_status`` (codes
    into :data:`ESTIMATOR_STATUS_NAMES`). ``dt`` [s]; ``outcome`` is ``"completed"`` or
    ``"plant_failed"`` (the loop diverged; ``failure`` says when, and the columns stop there).

    Faults and safety: ``u_plant`` (N, 2) the torque reaching the plant (``u`` after the injected
    actuator faults); ``faults`` (N,) the injected faults active at each sample, bit i =
    ``FAULT_NAMES[i]`` (see :meth:`fault_active`); ``safety`` (N,) the controller's safety
    flags after its update (bits :data:`SAFETY_FLAG_BITS`, names :data:`SAFETY_FLAG_NAMES`; 0
    without a :class:`~exohinf.SafeController`; see :meth:`flag`). ``y`` is NaN at a dropout.
    """

    _COLUMNS = ("t", "x", "x_hat", "x_ref", "u", "d", "d_tilde", "y", "V", "u_plant", "faults", "safety")

    def __init__(self, data: dict[str, Any]) -> None:
        self._data = data
        self.dt: float = data["dt"]
        self.t: Array = data["t"]
        self.x: Array = data["x"]
        self.x_hat: Array = data["x_hat"]
        self.x_ref: Array = data["x_ref"]
        self.u: Array = data["u"]
        self.d: Array = data["d"]
        self.d_tilde: Array = data["d_tilde"]
        self.y: Array = data["y"]
        self.V: Array = data["V"]
        self.diagnostics: dict[str, np.ndarray] = data["diagnostics"]
        self.u_plant: Array = data["u_plant"]
        self.faults: npt.NDArray[np.uint32] = data["faults"]
        self.safety: npt.NDArray[np.uint32] = data["safety"]
        self.outcome: str = data["outcome"]
        self.failure: str | None = data["failure"]

    def __len__(self) -> int:
        return len(self.t)

    def __repr__(self) -> str:
        span = f"{self.t[-1] + self.dt:g} s" if len(self) else "empty"
        return f"SimResult({len(self)} samples, dt={self.dt:g} s, {span}, {self.outcome})"

    def metrics(self, Q: npt.ArrayLike | None = None) -> dict[str, Any]:
        """Figures of merit (computed in Rust, exo-sim's ``Tracking``), errors e = x − x_ref.

        ``rms_error``, ``max_error`` (2,) [rad] per joint; ``settling_band`` (2,) [rad] =
        max(2 % of the reference angle's range, 0.5°); ``settling_time`` (2,) [s]: the time
        after which |e| stays within the band (0 if never outside, NaN if still outside at the
        end); ``peak_torque`` (2,) [N·m]; ``control_energy`` = ∫uᵀu dt; ``work`` (2,) =
        ∫|τⱼ q̇ⱼ| dt [J]; ``error_energy`` = ∫‖e‖²_Q dt (4-state error, Q default I4);
        ``disturbance_energy`` = ∫‖d̃‖² dt; ``hinf_ratio`` = their ratio, to compare with ρ²
        (NaN without a disturbance); ``control_not_ok``, ``estimator_fallbacks``,
        ``estimator_failures``: sample counts.
        """
        out = dict(_exohinf._tracking_metrics(self._data, Q))
        control = self.diagnostics["control_status"]
        estimator = self.diagnostics["estimator_status"]
        names = ESTIMATOR_STATUS_NAMES
        out["control_not_ok"] = int(np.count_nonzero(control != CONTROL_STATUS_NAMES.index("ok")))
        out["estimator_fallbacks"] = int(np.count_nonzero(estimator == names.index("bound_fallback")))
        failed = np.isin(estimator, [names.index("measurement_rejected"), names.index("prediction_failed")])
        out["estimator_failures"] = int(np.count_nonzero(failed))
        return out

    def fault_active(self, name: str) -> npt.NDArray[np.bool_]:
        """Per sample, whether an injected fault of kind ``name`` (in :data:`FAULT_NAMES`) acted."""
        if name not in FAULT_NAMES:
            raise ParameterError(f"fault name must be one of {FAULT_NAMES}, got {name!r}")
        return (self.faults & np.uint32(1 << FAULT_NAMES.index(name))) != 0

    def flag(self, name: str) -> npt.NDArray[np.bool_]:
        """Per sample, whether the safety flag ``name`` (in :data:`SAFETY_FLAG_NAMES`) was set."""
        if name not in SAFETY_FLAG_NAMES:
            raise ParameterError(f"safety flag name must be one of {SAFETY_FLAG_NAMES}, got {name!r}")
        return (self.safety & np.uint32(SAFETY_FLAG_BITS[SAFETY_FLAG_NAMES.index(name)])) != 0

    def to_csv(self, path: str | Path) -> Path:
        """Writes every column (one row per sample, a header line naming them) to ``path``."""
        names: list[str] = []
        blocks: list[np.ndarray] = []
        for key in self._COLUMNS:
            value = np.asarray(self._data[key], dtype=float)
            if value.ndim == 1:
                names.append(key)
                blocks.append(value[:, None])
            else:
                names.extend(f"{key}{i + 1}" for i in range(value.shape[1]))
                blocks.append(value)
        for key, value in self.diagnostics.items():
            names.append(key)
            blocks.append(np.asarray(value, dtype=float)[:, None])
        path = Path(path)
        np.savetxt(path, np.hstack(blocks), delimiter=",", header=",".join(names), comments="", fmt="%.17g")
        return path


def simulate(
    plant: _exohinf.Exoskeleton,
    controller: Any,
    reference: _exohinf.Reference,
    duration: float,
    estimator: _exohinf.HinfKalmanFilter | None = None,
    x0: npt.ArrayLike | None = None,
    noise_std: float | npt.ArrayLike = 0.0,
    disturbance: _exohinf.Disturbance | None = None,
    seed: int = 0,
    dt: float | None = None,
    substeps: int = 4,
    delay: int = 0,
    x_hat0: npt.ArrayLike | None = None,
    faults: Sequence[_exohinf.Fault] | None = None,
) -> SimResult:
    """Runs the closed loop for ``duration`` seconds (round(duration/dt) samples).

    ``plant``: the simulated leg; ``controller``: an exohinf controller (its copy is reset and
    used; the object is unchanged); ``reference``: a :class:`~exohinf.Reference`;
    ``estimator``: a :class:`~exohinf.HinfKalmanFilter` or None (full state measured);
    ``x0``: initial plant state (default: the reference's state at t = 0); ``x_hat0``: initial
    estimate handed to the estimator's and controller's reset (default x0); ``noise_std``
    [rad]: angle noise, a number or per joint; ``seed``: of the noise streams (the same seed
    gives the same run); ``dt``: sample period (default and required: the controller's, and the
    estimator's); ``delay``: sensor delay in samples; ``faults``: injected
    :class:`~exohinf.Fault` objects. Raises ParameterError for out-of-range settings (also ``seed``,
    ``substeps``, ``delay`` that are not integers in range) and InputError for malformed arrays.
    """
    _integer("seed", seed, 0, 2**64 - 1)
    _integer("substeps", substeps, 1, 2**32 - 1)
    _integer("delay", delay, 0, 2**63 - 1)
    data = _exohinf._simulate(
        plant,
        controller,
        reference,
        duration,
        estimator=estimator,
        x0=x0,
        noise_std=noise_std,
        disturbance=disturbance,
        seed=seed,
        dt=dt,
        substeps=substeps,
        delay=delay,
        x_hat0=x_hat0,
        faults=faults,
    )
    return SimResult(data)


def _integer(name: str, value: Any, lo: int, hi: int) -> None:
    """Raises ParameterError unless ``value`` is an integer (not a bool) in [lo, hi]."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    if not lo <= int(value) <= hi:
        raise ParameterError(f"{name} must be an integer in [{lo}, {hi}], got {value}")
