"""Type stubs of the Rust extension ``exohinf._exohinf``."""

from functools import partial
from typing import Any, Callable, ClassVar, Iterable, Literal, Mapping, Sequence, Union, final

import numpy as np
import numpy.typing as npt
from typing_extensions import Self, disjoint_base

# The PyO3 classes are built by `__new__` (stubs declare `__new__`, not `__init__`); all but
# BaselineController are final. Defaults PyO3 cannot render (constants, inf) read `...` at
# runtime, so they are `...` here too, with the value in a comment.

__all__ = [
    "ExoParams",
    "Exoskeleton",
    "HinfController",
    "BaselineController",
    "PdGravityController",
    "ComputedTorqueController",
    "SlidingModeController",
    "LqrController",
    "HinfKalmanFilter",
    "LinearHinfFilter",
    "Reference",
    "Disturbance",
    "_simulate",
    "_tracking_metrics",
    "CONTROL_STATUS_NAMES",
    "ESTIMATOR_STATUS_NAMES",
    "_simulate_batch",
    "PythonController",
    "plant_step",
    "SafetySettings",
    "SafeController",
    "SAFETY_FLAG_NAMES",
    "SAFETY_FLAG_BITS",
    "Fault",
    "FAULT_NAMES",
    "run_loop",
    "ExoController",
    "RiccatiReport",
    "care",
    "hinf_care",
    "hinf_care_report",
    "rho_min",
    "rho_min_bracket",
]

_ArrayLike = Union[npt.ArrayLike, Sequence[float]]
_Array = npt.NDArray[np.float64]
# A joint: "hip" / "knee" or 0 / 1.
_Joint = Union[str, int]
# What simulate and SafeController accept as a controller.
_Controller = Union[HinfController, BaselineController, PythonController, SafeController]

@final
class ExoParams:
    """Physical parameters of the two links, SI units."""

    # g defaults to 9.81.
    def __new__(
        cls, *, m1: float, m2: float, l1: float, l2: float, d1: float, d2: float,
        I1: float, I2: float, g: float = ...,
    ) -> Self: ...
    @staticmethod
    def default() -> ExoParams: ...
    # exo_thigh_mass defaults to 1.5 [kg], exo_shank_mass to 1.0 [kg], g to 9.81.
    @staticmethod
    def from_anthropometrics(
        body_mass: float, height: float, exo_thigh_mass: float = ...,
        exo_shank_mass: float = ..., g: float = ...,
    ) -> ExoParams: ...
    @property
    def m1(self) -> float: ...
    @property
    def m2(self) -> float: ...
    @property
    def l1(self) -> float: ...
    @property
    def l2(self) -> float: ...
    @property
    def d1(self) -> float: ...
    @property
    def d2(self) -> float: ...
    @property
    def I1(self) -> float: ...
    @property
    def I2(self) -> float: ...
    @property
    def g(self) -> float: ...
    def as_dict(self) -> dict[str, float]: ...
    def __reduce__(self) -> tuple[partial[ExoParams], tuple[()]]: ...
    # Compared by value, hence unhashable.
    def __eq__(self, value: object, /) -> bool: ...
    __hash__: ClassVar[None]  # type: ignore[assignment]

@final
class Exoskeleton:
    """M(q)q̈ + C(q, q̇) + G(q) = τ as ẋ = f(x) + g(x)u, x = [θ1, θ̇1, θ2, θ̇2]."""

    def __new__(cls, params: ExoParams | None = None) -> Self: ...
    @property
    def params(self) -> ExoParams: ...
    def mass_matrix(self, q: _ArrayLike) -> _Array: ...
    def coriolis(self, q: _ArrayLike, dq: _ArrayLike) -> _Array: ...
    def gravity(self, q: _ArrayLike) -> _Array: ...
    def forward_dynamics(self, q: _ArrayLike, dq: _ArrayLike, tau: _ArrayLike) -> _Array: ...
    def inverse_dynamics(self, q: _ArrayLike, dq: _ArrayLike, ddq: _ArrayLike) -> _Array: ...
    def drift(self, x: _ArrayLike) -> _Array: ...
    def input_matrix(self, x: _ArrayLike) -> _Array: ...
    def dynamics(self, x: _ArrayLike, u: _ArrayLike) -> _Array: ...
    def jacobians(self, x: _ArrayLike, u: _ArrayLike) -> tuple[_Array, _Array]: ...
    def energy(self, x: _ArrayLike) -> float: ...
    @staticmethod
    def state(q: _ArrayLike, dq: _ArrayLike) -> _Array: ...
    @staticmethod
    def split(x: _ArrayLike) -> tuple[_Array, _Array]: ...

@final
class HinfController:
    """The nonlinear H∞ controller: per sample linearize, solve the H∞ ARE, u = τ_d − K(x̂ − x_d)."""

    def __new__(
        cls, model: Exoskeleton, Q: _ArrayLike, r: float, rho: float, dt: float = 1e-3,
        mode: str = "feedforward", torque_limit: float | _ArrayLike | None = None,
        L: _ArrayLike | None = None, sampled_check: str = "refuse",
    ) -> Self: ...
    def update(
        self, x_hat: _ArrayLike, q_d: _ArrayLike, dq_d: _ArrayLike | None = None,
        ddq_d: _ArrayLike | None = None,
    ) -> _Array: ...
    def reset(self, x0: _ArrayLike | None = None) -> None: ...
    def gain_at(self, x: _ArrayLike, u: _ArrayLike) -> tuple[_Array, _Array]: ...
    def sampled_spectral_radius(self, x: _ArrayLike | None = None, u: _ArrayLike | None = None) -> float: ...
    @property
    def K(self) -> _Array: ...
    @property
    def P(self) -> _Array: ...
    @property
    def report(self) -> dict[str, Any]: ...
    @property
    def Q(self) -> _Array: ...
    @property
    def L(self) -> _Array: ...
    @property
    def r(self) -> float: ...
    @property
    def rho(self) -> float: ...
    @property
    def dt(self) -> float: ...
    @property
    def mode(self) -> str: ...
    @property
    def torque_limit(self) -> _Array: ...
    @property
    def model(self) -> Exoskeleton: ...

# The one subclassable class (no constructor of its own: build the subclasses).
@disjoint_base
class BaselineController:
    def update(
        self, x_hat: _ArrayLike, q_d: _ArrayLike, dq_d: _ArrayLike | None = None,
        ddq_d: _ArrayLike | None = None,
    ) -> _Array: ...
    @property
    def dt(self) -> float: ...

@final
class PdGravityController(BaselineController):
    def __new__(
        cls, model: Exoskeleton, kp: _ArrayLike, kd: _ArrayLike, dt: float = 1e-3,
        torque_limit: float | _ArrayLike | None = None,
    ) -> Self: ...

@final
class ComputedTorqueController(BaselineController):
    def __new__(
        cls, model: Exoskeleton, kp: _ArrayLike, kd: _ArrayLike, dt: float = 1e-3,
        torque_limit: float | _ArrayLike | None = None,
    ) -> Self: ...

@final
class SlidingModeController(BaselineController):
    def __new__(
        cls, model: Exoskeleton, lam: _ArrayLike, gain: _ArrayLike, boundary: _ArrayLike,
        dt: float = 1e-3, torque_limit: float | _ArrayLike | None = None,
    ) -> Self: ...

@final
class LqrController(BaselineController):
    """LQR designed once at (x_op, u_op): the H∞ equation as ρ → ∞, u = u_ff − K(x̂ − x_d)."""

    def __new__(
        cls, model: Exoskeleton, Q: _ArrayLike, r: float, x_op: _ArrayLike | None = None,
        u_op: _ArrayLike | None = None, dt: float = 1e-3, feedforward: bool = True,
        torque_limit: float | _ArrayLike | None = None,
    ) -> Self: ...
    @property
    def K(self) -> _Array: ...
    @property
    def P(self) -> _Array: ...
    @property
    def x_op(self) -> _Array: ...
    @property
    def u_op(self) -> _Array: ...
    @property
    def feedforward(self) -> bool: ...

@final
class PythonController:
    """A controller in Python, called back once per sample by ``simulate``."""

    def __new__(
        cls, update: Callable[[_Array, _Array, _Array, _Array], _ArrayLike], dt: float = 1e-3,
        reset: Callable[[_Array], object] | None = None,
    ) -> Self: ...
    @property
    def dt(self) -> float: ...

def plant_step(
    model: Exoskeleton, x: _ArrayLike, u: _ArrayLike, d: _ArrayLike | None = None,
    dt: float = 1e-3, substeps: int = 4,
) -> _Array: ...
# jobs: objects with the attributes of _simulate's arguments (plant may also be an ExoParams).
def _simulate_batch(
    jobs: Iterable[object], progress: Callable[[int], object] | None = None,
    threads: int | None = None, timing: bool = True, Q: _ArrayLike | None = None,
) -> dict[str, Any]: ...

@final
class HinfKalmanFilter:
    """Simon's H∞ filter with the nonlinear time update; measures θ1, θ2 by default."""

    def __new__(
        cls, model: Exoskeleton, dt: float, Q: _ArrayLike, R: _ArrayLike, theta: float = 0.0,
        W: _ArrayLike | None = None, H: _ArrayLike | None = None, x0: _ArrayLike | None = None,
        P0: _ArrayLike | None = None, substeps: int = 1,
    ) -> Self: ...
    def predict(self, u: _ArrayLike) -> None: ...
    def update(self, y: _ArrayLike) -> str: ...
    def step(self, y: _ArrayLike, u: _ArrayLike) -> _Array: ...
    def reset(self, x0: _ArrayLike | None = None) -> None: ...
    @property
    def x(self) -> _Array: ...
    @property
    def P(self) -> _Array: ...
    @property
    def fallbacks(self) -> int: ...
    @property
    def status(self) -> str: ...
    @property
    def dt(self) -> float: ...
    @property
    def theta(self) -> float: ...

@final
class LinearHinfFilter:
    def __new__(
        cls, F: _ArrayLike, G: _ArrayLike, H: _ArrayLike, Q: _ArrayLike, R: _ArrayLike,
        theta: float = 0.0, W: _ArrayLike | None = None, x0: _ArrayLike | None = None,
        P0: _ArrayLike | None = None,
    ) -> Self: ...
    def predict(self, u: _ArrayLike | None = None) -> None: ...
    def update(self, y: _ArrayLike) -> str: ...
    @property
    def x(self) -> _Array: ...
    @property
    def P(self) -> _Array: ...
    @property
    def fallbacks(self) -> int: ...

@final
class Reference:
    """A desired joint trajectory q_d(t) with analytic q̇_d, q̈_d."""

    @staticmethod
    def constant(q: _ArrayLike) -> Reference: ...
    @staticmethod
    def min_jerk_steps(q0: _ArrayLike, t_start: _ArrayLike, duration: _ArrayLike, q_target: _ArrayLike) -> Reference: ...
    @staticmethod
    def sinusoid(
        amplitude: _ArrayLike, frequency_hz: _ArrayLike, phase: _ArrayLike | None = None,
        offset: _ArrayLike | None = None,
    ) -> Reference: ...
    @staticmethod
    def multisine(offset: _ArrayLike, hip: _ArrayLike | None = None, knee: _ArrayLike | None = None) -> Reference: ...
    @staticmethod
    def from_samples(t: _ArrayLike, q: _ArrayLike, periodic: bool = False) -> Reference: ...
    def evaluate(self, t: float | _ArrayLike) -> tuple[_Array, _Array, _Array]: ...
    @property
    def kind(self) -> str: ...

@final
class Disturbance:
    """External joint torques: steps, sinusoids, impulses, band-limited noise, and sums (+)."""

    # t_end defaults to inf (here and in Fault).
    @staticmethod
    def step(
        joint_or_torques: _Joint | _ArrayLike, t0: float = 0.0, magnitude: float | None = None,
        t_end: float = ...,
    ) -> Disturbance: ...
    @staticmethod
    def sinusoid(
        joint_or_amplitudes: _Joint | _ArrayLike, frequency_hz: float,
        amplitude: float | None = None, phase: float = 0.0, t0: float = 0.0,
    ) -> Disturbance: ...
    @staticmethod
    def impulse(
        joint_or_areas: _Joint | _ArrayLike, t0: float, area: float | None = None, width: float = 0.01,
    ) -> Disturbance: ...
    @staticmethod
    def noise(std: float | _ArrayLike, cutoff_hz: float) -> Disturbance: ...
    def __add__(self, value: Disturbance, /) -> Disturbance: ...
    # 0 + d is d, so that sum(disturbances) works.
    def __radd__(self, value: Literal[0], /) -> Disturbance: ...

@final
class SafetySettings:
    """Torque and rate limits, joint range with a soft barrier, safe torque, watchdog."""

    def __new__(
        cls, *, torque_limit: float | _ArrayLike | None = None,
        torque_rate_limit: float | _ArrayLike | None = None, q_min: float | _ArrayLike | None = None,
        q_max: float | _ArrayLike | None = None, barrier_margin: float | None = None,
        barrier_stiffness: float | _ArrayLike | None = None,
        barrier_damping: float | _ArrayLike | None = None, clamp_reference: bool = True,
        safe_torque: str = "zero", watchdog_samples: int = 20,
    ) -> Self: ...
    @staticmethod
    def unlimited() -> SafetySettings: ...
    @property
    def torque_limit(self) -> _Array: ...
    @property
    def torque_rate_limit(self) -> _Array: ...
    @property
    def q_min(self) -> _Array: ...
    @property
    def q_max(self) -> _Array: ...
    @property
    def barrier_margin(self) -> float: ...
    @property
    def barrier_stiffness(self) -> _Array: ...
    @property
    def barrier_damping(self) -> _Array: ...
    @property
    def clamp_reference(self) -> bool: ...
    @property
    def safe_torque(self) -> str: ...
    @property
    def watchdog_samples(self) -> int: ...

@final
class SafeController:
    """Any exohinf controller behind the safety layer."""

    def __new__(
        cls, controller: _Controller, safety: SafetySettings | None = None, model: Exoskeleton | None = None,
    ) -> Self: ...
    def update(
        self, x_hat: _ArrayLike, q_d: _ArrayLike, dq_d: _ArrayLike | None = None,
        ddq_d: _ArrayLike | None = None, measured: bool = True,
    ) -> _Array: ...
    def reset(self, x0: _ArrayLike | None = None) -> None: ...
    def clear_faults(self) -> None: ...
    @property
    def flags(self) -> list[str]: ...
    @property
    def faults(self) -> list[str]: ...
    @property
    def safe_torque(self) -> _Array: ...
    @property
    def controller(self) -> _Controller: ...
    @property
    def safety(self) -> SafetySettings: ...
    @property
    def model(self) -> Exoskeleton: ...
    @property
    def dt(self) -> float: ...

@final
class ExoController:
    """The H∞ controller and filter behind the ros2_control lifecycle, one tick per ``update``."""

    STATE_INTERFACES: ClassVar[tuple[str, str]]
    COMMAND_INTERFACES: ClassVar[tuple[str, str]]
    ESTIMATED_INTERFACES: ClassVar[tuple[str, str, str, str]]
    def __new__(cls, model: Exoskeleton, reference: Reference) -> Self: ...
    def configure(
        self, controller: HinfController, filter: HinfKalmanFilter, update_rate_hz: float = 1000.0,
    ) -> None: ...
    def activate(self, x0: _ArrayLike) -> None: ...
    def deactivate(self) -> None: ...
    def update(
        self, t: float, dt: float, measurement: Mapping[str, float | None] | None,
    ) -> Literal["ok", "inactive", "period_mismatch", "degraded"]: ...
    @property
    def command(self) -> dict[str, float]: ...
    @property
    def estimate(self) -> dict[str, float]: ...
    @property
    def controller_status(self) -> str: ...
    @property
    def estimator_status(self) -> str: ...
    @property
    def state(self) -> Literal["unconfigured", "inactive", "active"]: ...
    @property
    def update_rate_hz(self) -> float: ...
    def set_safety(self, safety: SafetySettings) -> None: ...
    @property
    def flags(self) -> list[str]: ...
    def clear_faults(self) -> None: ...

@final
class Fault:
    """An injected fault over a window [t0, t_end) of a simulation."""

    @staticmethod
    def dropout(t0: float, t_end: float = ...) -> Fault: ...
    @staticmethod
    def stuck(joint: _Joint, t0: float, t_end: float = ...) -> Fault: ...
    @staticmethod
    def spike(joint: _Joint, t0: float, magnitude: float) -> Fault: ...
    @staticmethod
    def actuator_saturation(limit: float | _ArrayLike, t0: float = 0.0, t_end: float = ...) -> Fault: ...
    @staticmethod
    def motor_loss(joint: _Joint, t0: float = 0.0, t_end: float = ...) -> Fault: ...
    @staticmethod
    def shank_load(mass: float, t0: float = 0.0, t_end: float = ..., distance: float | None = None) -> Fault: ...
    @staticmethod
    def load_torque(
        joint_or_torques: _Joint | _ArrayLike, t0: float = 0.0, magnitude: float | None = None,
        t_end: float = ...,
    ) -> Fault: ...
    @property
    def kind(self) -> str: ...
    @property
    def t0(self) -> float: ...
    @property
    def t_end(self) -> float: ...

CONTROL_STATUS_NAMES: tuple[str, ...]
ESTIMATOR_STATUS_NAMES: tuple[str, ...]
FAULT_NAMES: tuple[str, ...]
SAFETY_FLAG_NAMES: tuple[str, ...]
SAFETY_FLAG_BITS: tuple[int, ...]

def _simulate(
    plant: Exoskeleton, controller: _Controller, reference: Reference, duration: float,
    estimator: HinfKalmanFilter | None = None, x0: _ArrayLike | None = None,
    noise_std: float | _ArrayLike | None = None, disturbance: Disturbance | None = None,
    seed: int = 0, dt: float | None = None, substeps: int = 4, delay: int = 0,
    x_hat0: _ArrayLike | None = None, faults: Iterable[Fault] | None = None,
) -> dict[str, Any]: ...
def _tracking_metrics(data: dict[str, Any], Q: _ArrayLike | None = None) -> dict[str, Any]: ...
def run_loop(
    rate: float = 1000.0, seconds: float = 10.0, cpu: int | None = None,
    fifo: int | None = None, spin_us: int = 50, prewarm: bool = False,
) -> str: ...

# Riccati solver

_RiccatiPath = Literal["Schur", "SchurRefined", "Warm", "WarmFallbackToSchur", "WarmFallbackToSchurRefined"]

@final
class RiccatiReport:
    """What one Riccati solve found (read-only).

    residual: ‖AᵀP + PA + Q − PSP‖_F / ‖ |Q| + |Aᵀ||P| + |P||A| + |P||S||P| ‖_F (entrywise |·|);
    min_eig_p, max_eig_p: extreme eigenvalues of P; max_real_closed_loop: max Re λ(A − SP)
    (all three NaN with spectra=False); iterations = qr_sweeps + newton_steps; path: the path taken;
    rcond: reciprocal 1-norm condition number of U11 and imaginary_axis_distance:
    min |Re λ(H)| / ‖H‖_F (both NaN on the warm path).
    """

    @property
    def residual(self) -> float: ...
    @property
    def min_eig_p(self) -> float: ...
    @property
    def max_eig_p(self) -> float: ...
    @property
    def max_real_closed_loop(self) -> float: ...
    @property
    def iterations(self) -> int: ...
    @property
    def qr_sweeps(self) -> int: ...
    @property
    def newton_steps(self) -> int: ...
    @property
    def path(self) -> _RiccatiPath: ...
    @property
    def rcond(self) -> float: ...
    @property
    def imaginary_axis_distance(self) -> float: ...
    def as_dict(self) -> dict[str, float | int | str]: ...

def care(A: npt.ArrayLike, B: npt.ArrayLike, Q: npt.ArrayLike, R: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Stabilizing solution of AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0 (R symmetric invertible, possibly
    indefinite), shape (n, n), 1 ≤ n ≤ 16, B (n, m) with m ≤ 32.

    Raises InputError (shapes, non-finite, Q or R not symmetric, R singular, B R⁻¹ Bᵀ over- or
    underflowing in double) or RiccatiError(reason in {"NoStabilizingSolution", "IllConditioned",
    "NoConvergence", "SolutionOutOfRange"}). A, S and Q of any magnitude are solved in an exactly
    scaled frame. The
    Newton refinement corrects the residual of S = B R⁻¹ Bᵀ in factored form, in double-double
    with R⁻¹ itself refined to double-double: P solves the equation of the data given, not of S
    rounded to double (for κ(R) up to 1e10, within 1.3e-13 of the exact solution in
    tests/test_riccati.py).
    """

def hinf_care(
    A: npt.ArrayLike,
    B: npt.ArrayLike,
    Q: npt.ArrayLike,
    r: float,
    rho: float,
    L: npt.ArrayLike | None = None,
    *,
    warm_start: npt.ArrayLike | None = None,
) -> npt.NDArray[np.float64]:
    """Stabilizing, positive definite P of AᵀP + PA + Q − P[(2/r)BBᵀ − ρ⁻²LLᵀ]P = 0 (L = I if None),
    shape (n, n). With warm_start (the previous sample's P): Newton's method, falling back to the
    ordered Schur method. The Newton steps correct the residual of S in factored form (exact in
    double-double): P solves the equation of the data given, not of S rounded to double. Raises
    ParameterError (r, rho not finite and > 0, or 2/r, 1/rho² out of the double range),
    InputError (also for B, L whose products over- or underflow in S), or RiccatiError with reason
    "NoStabilizingSolution", "NotPositiveDefinite", "IllConditioned", "NoConvergence" (the
    message gives rho_min when rho is below it) or "SolutionOutOfRange".
    """

def hinf_care_report(
    A: npt.ArrayLike,
    B: npt.ArrayLike,
    Q: npt.ArrayLike,
    r: float,
    rho: float,
    L: npt.ArrayLike | None = None,
    *,
    warm_start: npt.ArrayLike | None = None,
    refine: bool = True,
    balance: bool = False,
    spectra: bool = True,
    ordering: str = "shifts",
) -> tuple[npt.NDArray[np.float64], RiccatiReport]:
    """As hinf_care, returning (P, report); refine/balance/spectra are the solver settings;
    ordering is how the Schur method orders the Hamiltonian's Schur form: "shifts" (the default:
    the unstable eigenvalues deflated by QR sweeps with them as shifts, falling back to swaps)
    or "swaps" (the Bai–Demmel reordering of the real Schur form). Raises ParameterError for
    another ordering."""

def rho_min(
    A: npt.ArrayLike, B: npt.ArrayLike, Q: npt.ArrayLike, r: float, L: npt.ArrayLike | None = None, rtol: float = 1e-6
) -> float:
    """Smallest ρ with a stabilizing, positive definite H∞ solution (bisection to rtol; the
    feasible upper end of the final bracket)."""

def rho_min_bracket(
    A: npt.ArrayLike, B: npt.ArrayLike, Q: npt.ArrayLike, r: float, L: npt.ArrayLike | None = None, rtol: float = 1e-6
) -> tuple[float, float, float]:
    """(rho, lower, upper): ρ_min and the final bracket (lower infeasible, upper = rho feasible;
    lower = 0.0 when every ρ tried down to 2⁻⁶⁴ was feasible)."""
