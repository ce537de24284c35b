"""NumPy reference model of the 2-DOF hip/knee exoskeleton (the test oracle).

Plain NumPy, written to be read next to the paper (Rigatos et al., "A nonlinear optimal control
approach for a lower-limb robotic exoskeleton", sections 2–3) and ``model-errata.md``. The Rust
core is checked against this module; this module is checked against SymPy, Pinocchio and an
energy-conservation test.

Conventions (the paper's):

* q = [θ1, θ2]: θ1 is the thigh's angle from the downward vertical; θ2 is the knee angle, taken so
  that the shank's absolute angle is θ1 − θ2. τ = [τ1, τ2] are the torques conjugate to θ1, θ2.
  A knee motor torque τk that turns the shank the same way as a positive θ1 is τ2 = −τk.
* State x = [θ1, θ̇1, θ2, θ̇2], input u = τ. SI units, radians.
* Link 1 (thigh + exoskeleton link): length l1, mass m1 at d1 from the hip, inertia I1 about its
  centre of mass. Link 2 (shank + foot + link): length l2, mass m2 at d2 from the knee, inertia
  I2 about its centre of mass.

With h = m2 l1 d2 the model is M(q) q̈ + C(q, q̇) + G(q) = τ,

    M11 = I1 + I2 + m1 d1² + m2 l1² + m2 d2² + 2 h cos θ2
    M12 = M21 = −(I2 + m2 d2² + h cos θ2),      M22 = I2 + m2 d2²
    C1 = −h sin θ2 · θ̇2 (2 θ̇1 − θ̇2),           C2 = h sin θ2 · θ̇1²
    G1 = g (m1 d1 + m2 l1) sin θ1 + g m2 d2 sin(θ1 − θ2),   G2 = −g m2 d2 sin(θ1 − θ2)

and in state-space form ẋ = f(x) + g(x) u with f = [x2, f2, x4, f4], [f2, f4] = −M⁻¹(C + G),
and g(x) having zero rows 0 and 2 and M⁻¹ in rows 1 and 3.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from exohinf._errors import InputError, ParameterError

__all__ = ["ExoParams", "Exoskeleton", "PrintedModel"]

# Winter, "Biomechanics and Motor Control of Human Movement", 4th ed. (2009), table 4.1:
# segment mass / body mass, centre of mass / segment length (from the proximal joint),
# radius of gyration about the centre of mass / segment length.
_THIGH_MASS, _THIGH_COM, _THIGH_GYRATION = 0.100, 0.433, 0.323
_SHANK_MASS, _SHANK_COM, _SHANK_GYRATION = 0.061, 0.606, 0.416  # leg and foot
# Winter, figure 4.1: segment lengths / body height.
_THIGH_LENGTH, _SHANK_LENGTH = 0.245, 0.246


@dataclass(frozen=True)
class ExoParams:
    """Physical parameters of the two links (SI units).

    Raises ``ParameterError`` unless every field is finite, m1, m2, l1, l2, I1, I2, d2 > 0,
    0 < d1 <= l1 and g >= 0.
    """

    m1: float
    m2: float
    l1: float
    l2: float
    d1: float
    d2: float
    I1: float
    I2: float
    g: float = 9.81

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise ParameterError(
                    f"{field.name} must be a real number, got {value!r}"
                ) from None
            if not math.isfinite(number):
                raise ParameterError(f"{field.name} must be finite, got {number!r}")
            object.__setattr__(self, field.name, number)
        for name in ("m1", "m2", "l1", "l2", "d1", "d2", "I1", "I2"):
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.d1 > self.l1:
            raise ParameterError(f"d1 must be <= l1 = {self.l1!r}, got {self.d1!r}")
        if self.g < 0.0:
            raise ParameterError(f"g must be >= 0, got {self.g!r}")

    @classmethod
    def from_anthropometrics(
        cls,
        body_mass: float,
        height: float,
        exo_thigh_mass: float = 1.5,
        exo_shank_mass: float = 1.0,
        g: float = 9.81,
    ) -> ExoParams:
        """Limb segments from Winter (2009) table 4.1 plus the exoskeleton's links.

        Thigh: mass 0.100 M, length 0.245 H, centre of mass 0.433 l1 from the hip, radius of
        gyration 0.323 l1. Shank and foot: mass 0.061 M, length 0.246 H, centre of mass 0.606 l2
        from the knee, radius of gyration 0.416 l2. Each exoskeleton link is a uniform rod along
        its segment (centre of mass at half length, inertia m L²/12), combined with the segment
        by the parallel-axis theorem:
        m = ms + me, d = (ms cs + me L/2)/m, I = Is + ms (cs − d)² + me L²/12 + me (L/2 − d)².
        """
        args = {
            "body_mass": body_mass,
            "height": height,
            "exo_thigh_mass": exo_thigh_mass,
            "exo_shank_mass": exo_shank_mass,
        }
        for name, value in args.items():
            try:
                args[name] = float(value)
            except (TypeError, ValueError):
                raise ParameterError(f"{name} must be a real number, got {value!r}") from None
            if not math.isfinite(args[name]):
                raise ParameterError(f"{name} must be finite, got {args[name]!r}")
        for name in ("body_mass", "height"):
            if args[name] <= 0.0:
                raise ParameterError(f"{name} must be > 0, got {args[name]!r}")
        for name in ("exo_thigh_mass", "exo_shank_mass"):
            if args[name] < 0.0:
                raise ParameterError(f"{name} must be >= 0, got {args[name]!r}")

        def combine(
            segment_mass: float, com: float, gyration: float, length: float, exo_mass: float
        ) -> tuple[float, float, float]:
            mass = segment_mass + exo_mass
            distance = (segment_mass * com + exo_mass * length / 2.0) / mass
            inertia = (
                segment_mass * gyration**2
                + segment_mass * (com - distance) ** 2
                + exo_mass * length**2 / 12.0
                + exo_mass * (length / 2.0 - distance) ** 2
            )
            return mass, distance, inertia

        M, H = args["body_mass"], args["height"]
        l1, l2 = _THIGH_LENGTH * H, _SHANK_LENGTH * H
        m1, d1, I1 = combine(
            _THIGH_MASS * M, _THIGH_COM * l1, _THIGH_GYRATION * l1, l1, args["exo_thigh_mass"]
        )
        m2, d2, I2 = combine(
            _SHANK_MASS * M, _SHANK_COM * l2, _SHANK_GYRATION * l2, l2, args["exo_shank_mass"]
        )
        return cls(m1=m1, m2=m2, l1=l1, l2=l2, d1=d1, d2=d2, I1=I1, I2=I2, g=g)

    @classmethod
    def default(cls) -> ExoParams:
        """A 75 kg, 1.75 m adult with a 1.5 kg thigh link and a 1.0 kg shank link."""
        return cls.from_anthropometrics(75.0, 1.75)

    def as_dict(self) -> dict[str, float]:
        """The fields as a plain dict (m1, m2, l1, l2, d1, d2, I1, I2, g)."""
        return asdict(self)


def _array(name: str, value: object, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape``, else ``InputError`` naming ``name``."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"{name} must be a float array of shape {shape}, got {type(value).__name__}"
        ) from None
    if array.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} must be finite, got {array.tolist()}")
    return array


class Exoskeleton:
    """The correct Euler–Lagrange model of the exoskeleton (see the module docstring)."""

    def __init__(self, params: ExoParams) -> None:
        if not isinstance(params, ExoParams):
            raise TypeError(f"params must be an ExoParams, got {type(params).__name__}")
        self.params = params
        p = params
        self._h = p.m2 * p.l1 * p.d2
        self._m22 = p.I2 + p.m2 * p.d2**2
        self._m11_const = p.I1 + p.m1 * p.d1**2 + p.m2 * p.l1**2 + self._m22
        self._g1 = p.g * (p.m1 * p.d1 + p.m2 * p.l1)
        self._g2 = p.g * p.m2 * p.d2

    def _mass(self, theta2: float) -> np.ndarray:
        h, m22 = self._h, self._m22
        c2 = math.cos(theta2)
        m12 = -(m22 + h * c2)
        return np.array([[self._m11_const + 2.0 * h * c2, m12], [m12, m22]])

    def _coriolis(self, theta2: float, dtheta1: float, dtheta2: float) -> np.ndarray:
        hs2 = self._h * math.sin(theta2)
        return np.array([-hs2 * dtheta2 * (2.0 * dtheta1 - dtheta2), hs2 * dtheta1**2])

    def _gravity(self, theta1: float, theta2: float) -> np.ndarray:
        s12 = math.sin(theta1 - theta2)
        return np.array([self._g1 * math.sin(theta1) + self._g2 * s12, -self._g2 * s12])

    def _accel(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """q̈ = M⁻¹(u − C − G)."""
        t1, dt1, t2, dt2 = x
        rhs = u - self._coriolis(t2, dt1, dt2) - self._gravity(t1, t2)
        return np.linalg.solve(self._mass(t2), rhs)

    def mass_matrix(self, q: object) -> np.ndarray:
        """M(q), (2, 2), symmetric positive definite."""
        q = _array("q", q, (2,))
        return self._mass(q[1])

    def coriolis(self, q: object, dq: object) -> np.ndarray:
        """C(q, q̇) = [−h sin θ2 θ̇2 (2 θ̇1 − θ̇2), h sin θ2 θ̇1²], (2,)."""
        q = _array("q", q, (2,))
        dq = _array("dq", dq, (2,))
        return self._coriolis(q[1], dq[0], dq[1])

    def gravity(self, q: object) -> np.ndarray:
        """G(q) = ∂P/∂q, (2,)."""
        q = _array("q", q, (2,))
        return self._gravity(q[0], q[1])

    def drift(self, x: object) -> np.ndarray:
        """f(x) = [x2, f2, x4, f4] with [f2, f4] = −M⁻¹(C + G), (4,)."""
        x = _array("x", x, (4,))
        a = self._accel(x, np.zeros(2))
        return np.array([x[1], a[0], x[3], a[1]])

    def input_matrix(self, x: object) -> np.ndarray:
        """g(x), (4, 2): rows 0 and 2 zero, rows 1 and 3 equal to M⁻¹."""
        x = _array("x", x, (4,))
        out = np.zeros((4, 2))
        out[[1, 3], :] = np.linalg.inv(self._mass(x[2]))
        return out

    def dynamics(self, x: object, u: object) -> np.ndarray:
        """ẋ = f(x) + g(x) u, (4,)."""
        x = _array("x", x, (4,))
        u = _array("u", u, (2,))
        a = self._accel(x, u)
        return np.array([x[1], a[0], x[3], a[1]])

    def jacobians(self, x: object, u: object) -> tuple[np.ndarray, np.ndarray]:
        """A = ∇x[f(x) + g(x) u] (4, 4) and B = g(x) (4, 2), in closed form.

        Differentiating M q̈ + C + G = u with respect to a state x_i at fixed u gives
        ∂q̈/∂x_i = M⁻¹ (−∂M/∂x_i q̈ − ∂C/∂x_i − ∂G/∂x_i), which is the paper's quotient rule
        (eqs. 38–43, the ∇x f and ∇x g·u terms together) written with the inverse. The nonzero
        partial derivatives (with s2 = sin x3, c2 = cos x3, c12 = cos(x1 − x3)):

            ∂M/∂x3 = h s2 [[−2, 1], [1, 0]]
            ∂C1/∂x2 = −2 h s2 x4,   ∂C1/∂x3 = −h c2 x4 (2 x2 − x4),   ∂C1/∂x4 = −2 h s2 (x2 − x4)
            ∂C2/∂x2 = 2 h s2 x2,    ∂C2/∂x3 = h c2 x2²
            ∂G1/∂x1 = g (m1 d1 + m2 l1) cos x1 + g m2 d2 c12,   ∂G1/∂x3 = −g m2 d2 c12
            ∂G2/∂x1 = −g m2 d2 c12,                           ∂G2/∂x3 = g m2 d2 c12
        """
        x = _array("x", x, (4,))
        u = _array("u", u, (2,))
        t1, dt1, t2, dt2 = x
        h = self._h
        s2, c2 = math.sin(t2), math.cos(t2)
        c12 = math.cos(t1 - t2)
        mass_inv = np.linalg.inv(self._mass(t2))
        accel = mass_inv @ (u - self._coriolis(t2, dt1, dt2) - self._gravity(t1, t2))

        # d(C + G)/dx, columns x1..x4; then add dM/dx3 · q̈ into the x3 column.
        dcg = np.array(
            [
                [
                    self._g1 * math.cos(t1) + self._g2 * c12,
                    -2.0 * h * s2 * dt2,
                    -h * c2 * dt2 * (2.0 * dt1 - dt2) - self._g2 * c12,
                    -2.0 * h * s2 * (dt1 - dt2),
                ],
                [-self._g2 * c12, 2.0 * h * s2 * dt1, h * c2 * dt1**2 + self._g2 * c12, 0.0],
            ]
        )
        dcg[:, 2] += h * s2 * np.array([-2.0 * accel[0] + accel[1], accel[0]])
        daccel = -mass_inv @ dcg

        A = np.zeros((4, 4))
        A[0, 1] = 1.0
        A[2, 3] = 1.0
        A[[1, 3], :] = daccel
        B = np.zeros((4, 2))
        B[[1, 3], :] = mass_inv
        return A, B

    def energy(self, x: object) -> float:
        """E = ½ q̇ᵀ M q̇ + m1 g y_m1 + m2 g y_m2 (eqs. 1–2: heights above the foot level)."""
        x = _array("x", x, (4,))
        p = self.params
        t1, dt1, t2, dt2 = x
        dq = np.array([dt1, dt2])
        kinetic = 0.5 * dq @ self._mass(t2) @ dq
        y1 = (p.l1 + p.l2) - p.d1 * math.cos(t1)
        y2 = (p.l1 + p.l2) - p.l1 * math.cos(t1) - p.d2 * math.cos(t1 - t2)
        return float(kinetic + p.g * (p.m1 * y1 + p.m2 * y2))

    def inverse_dynamics(self, q: object, dq: object, ddq: object) -> np.ndarray:
        """τ = M q̈ + C + G, (2,)."""
        q = _array("q", q, (2,))
        dq = _array("dq", dq, (2,))
        ddq = _array("ddq", ddq, (2,))
        return (
            self._mass(q[1]) @ ddq
            + self._coriolis(q[1], dq[0], dq[1])
            + self._gravity(q[0], q[1])
        )

    def forward_dynamics(self, q: object, dq: object, tau: object) -> np.ndarray:
        """q̈ = M⁻¹(τ − C − G), (2,)."""
        q = _array("q", q, (2,))
        dq = _array("dq", dq, (2,))
        tau = _array("tau", tau, (2,))
        return self._accel(np.array([q[0], dq[0], q[1], dq[1]]), tau)


class PrintedModel:
    """The model exactly as printed in the paper (eqs. 24, 26, 27), errors included.

    Kept only to document why the project deviates from the paper (it does not conserve energy):

        M11 = m1 d1³ + I1 + m1 l1² + m1 d1² + 2 m2 l1 d2 cos θ2 + I2
        M12 = −m2 d2² − m2 l1 d2 cos θ2 − I2,   M21 = −m2 d2² − m2 l1 d2 sin θ2 − I2
        M22 = m2 d2² + I2
        C1 = −m2 l1 d2 sin θ2 θ̇2 (2 θ̇1 − θ̇2),   C2 = 2 m2 l1 d2 sin θ2 θ̇1²
        G1 = (m1 g d1 + m2 g l1) sin θ1 + m2 g d2 sin(θ1 − θ2),   G2 = m2 g d2 sin(θ1 − θ2)

    and q̈ = M⁻¹(τ − C − G) (eq. 30) with the printed, non-symmetric M.
    """

    def __init__(self, params: ExoParams) -> None:
        if not isinstance(params, ExoParams):
            raise TypeError(f"params must be an ExoParams, got {type(params).__name__}")
        self.params = params

    def mass_matrix(self, q: object) -> np.ndarray:
        """The printed M(q) of eq. 26 (not symmetric)."""
        q = _array("q", q, (2,))
        p = self.params
        h = p.m2 * p.l1 * p.d2
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        m11 = p.m1 * p.d1**3 + p.I1 + p.m1 * p.l1**2 + p.m1 * p.d1**2 + 2.0 * h * c2 + p.I2
        m12 = -p.m2 * p.d2**2 - h * c2 - p.I2
        m21 = -p.m2 * p.d2**2 - h * s2 - p.I2
        return np.array([[m11, m12], [m21, p.m2 * p.d2**2 + p.I2]])

    def coriolis(self, q: object, dq: object) -> np.ndarray:
        """The printed C(q, q̇) of eq. 27."""
        q = _array("q", q, (2,))
        dq = _array("dq", dq, (2,))
        p = self.params
        hs2 = p.m2 * p.l1 * p.d2 * math.sin(q[1])
        return np.array([-hs2 * dq[1] * (2.0 * dq[0] - dq[1]), 2.0 * hs2 * dq[0] ** 2])

    def gravity(self, q: object) -> np.ndarray:
        """The printed G(q) of eq. 27."""
        q = _array("q", q, (2,))
        p = self.params
        s12 = math.sin(q[0] - q[1])
        return np.array(
            [
                (p.m1 * p.g * p.d1 + p.m2 * p.g * p.l1) * math.sin(q[0]) + p.m2 * p.g * p.d2 * s12,
                p.m2 * p.g * p.d2 * s12,
            ]
        )

    def dynamics(self, x: object, u: object) -> np.ndarray:
        """ẋ = [x2, q̈1, x4, q̈2] with q̈ = M⁻¹(u − C − G) from the printed M, C, G."""
        x = _array("x", x, (4,))
        u = _array("u", u, (2,))
        q, dq = x[[0, 2]], x[[1, 3]]
        accel = np.linalg.solve(self.mass_matrix(q), u - self.coriolis(q, dq) - self.gravity(q))
        return np.array([x[1], accel[0], x[3], accel[1]])


# =============================================================================================
# The closed loop, for the tests: the H∞ Riccati equation, the controller, the H∞ Kalman filter,
# the RK4 plant step and the simulation loop. Plain NumPy/SciPy, one Python loop iteration per
# sample: this is the oracle the Rust core (``exo-core``'s ``hinf``, ``filter`` and ``plant``,
# ``exo-sim``'s ``run``) is compared with, written to be read, not to be fast (SciPy's ARE alone
# takes about 1.5 ms per sample).
# =============================================================================================

from collections import deque  # noqa: E402
from typing import Callable, Optional  # noqa: E402

from exohinf._errors import RiccatiError  # noqa: E402

__all__ += [
    "hinf_care",
    "HinfController",
    "HinfKalmanFilter",
    "rk4_step",
    "simulate",
    "ReferenceSimResult",
    "sinusoid_reference",
    "multisine_reference",
    "min_jerk_reference",
    "spline_reference",
    "step_disturbance",
    "sinusoid_disturbance",
    "impulse_disturbance",
    "sum_disturbances",
]

#: P counts as positive definite when λ_min(P) > PD_RTOL·λ_max(P) (the Rust solver's default).
PD_RTOL = 1e-13
#: Largest accepted relative residual of a Riccati solution (the Rust solver's default).
MAX_RESIDUAL = 1e-8


def _symmetric_psd(name: str, value: object, n: int, definite: bool = False) -> np.ndarray:
    """The symmetric part of a symmetric (to 1e-12 of its largest entry) PSD (or PD) matrix."""
    m = _array(name, value, (n, n))
    scale = float(np.max(np.abs(m))) if m.size else 0.0
    if np.max(np.abs(m - m.T)) > 1e-12 * scale:
        raise ParameterError(f"{name} must be symmetric")
    m = 0.5 * (m + m.T)
    lowest = float(np.min(np.linalg.eigvalsh(m)))
    if definite and not lowest > 0.0:
        raise ParameterError(f"{name} must be positive definite, smallest eigenvalue {lowest!r}")
    if not definite and lowest < -1e-12 * scale:
        raise ParameterError(f"{name} must be positive semidefinite, smallest eigenvalue {lowest!r}")
    return m


def _relative_residual(A: np.ndarray, S: np.ndarray, Q: np.ndarray, P: np.ndarray) -> float:
    """‖AᵀP + PA + Q − PSP‖_F over the Frobenius norm of the entrywise magnitudes of its terms
    (the Rust report's definition: rounding level is a small multiple of ε)."""
    residual = A.T @ P + P @ A + Q - P @ S @ P
    aP, aA, aS = np.abs(P), np.abs(A), np.abs(S)
    scale = np.abs(Q) + aA.T @ aP + aP @ aA + aP @ aS @ aP
    return float(np.linalg.norm(residual) / max(np.linalg.norm(scale), np.finfo(float).tiny))


def hinf_care(
    A: object, B: object, Q: object, r: float, rho: float, L: object | None = None, balanced: bool = False
) -> np.ndarray:
    """The stabilizing, positive definite solution P of the H∞ Riccati equation (eq. 51)

        AᵀP + PA + Q − P((2/r) B Bᵀ − (1/ρ²) L Lᵀ) P = 0,

    by ``scipy.linalg.solve_continuous_are`` with B̃ = [B, L] and the indefinite
    R̃ = block_diag((r/2) I_m, −ρ² I_l), since B̃ R̃⁻¹ B̃ᵀ = (2/r)BBᵀ − (1/ρ²)LLᵀ.
    ``balanced`` is SciPy's option: on the exoskeleton's linearizations its balancing brings
    P to about 1e-14 of the Rust solution instead of 1e-13 without, at three times the cost
    (about 2.8 ms instead of 0.8 ms per solve), so the simulation loop leaves it off.

    Raises ``RiccatiError`` (``reason`` as the Rust solver's) for non-finite data
    (``"NonFiniteInput"``), when SciPy finds no solution or A − SP is not Hurwitz
    (``"NoStabilizingSolution"``), when P is not positive definite (λ_min ≤ 1e-13 λ_max,
    ``"NotPositiveDefinite"``) or its relative residual exceeds 1e-8 (``"IllConditioned"``).
    """
    from scipy import linalg

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n, m = B.shape
    L = np.eye(n) if L is None else np.asarray(L, dtype=float)
    data = [A, B, Q, L, np.array([r, rho], dtype=float)]
    if not all(np.all(np.isfinite(v)) for v in data):
        raise RiccatiError("non-finite value in the Riccati data", "NonFiniteInput")
    if not (r > 0.0 and rho > 0.0):
        raise RiccatiError(f"r and rho must be > 0, got r={r!r}, rho={rho!r}", "InvalidArgument")
    b_ext = np.hstack([B, L])
    r_ext = np.diag(np.concatenate([np.full(m, 0.5 * r), np.full(L.shape[1], -(rho**2))]))
    try:
        P = linalg.solve_continuous_are(A, b_ext, Q, r_ext, balanced=balanced)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise RiccatiError(f"no stabilizing solution (SciPy: {exc})", "NoStabilizingSolution") from None
    if not np.all(np.isfinite(P)):
        raise RiccatiError("SciPy returned a non-finite solution", "NoStabilizingSolution")
    P = 0.5 * (P + P.T)
    S = (2.0 / r) * B @ B.T - (1.0 / rho**2) * L @ L.T
    max_real = float(np.max(np.linalg.eigvals(A - S @ P).real))
    if not max_real < 0.0:
        raise RiccatiError(
            f"no stabilizing solution: max Re λ(A − SP) = {max_real:.3e} >= 0", "NoStabilizingSolution"
        )
    eig = np.linalg.eigvalsh(P)
    if not (eig[0] > 0.0 and eig[0] > PD_RTOL * abs(eig[-1])):
        raise RiccatiError(
            f"the stabilizing solution is not positive definite: eigenvalues in [{eig[0]:.3e}, {eig[-1]:.3e}]",
            "NotPositiveDefinite",
        )
    residual = _relative_residual(A, S, Q, P)
    if not residual <= MAX_RESIDUAL:
        raise RiccatiError(f"relative residual {residual:.3e} > {MAX_RESIDUAL:g}", "IllConditioned")
    return P


def _torque_limit(value: object) -> np.ndarray:
    if value is None:
        return np.full(2, np.inf)
    limit = np.asarray(value, dtype=float)
    limit = np.full(2, float(limit)) if limit.ndim == 0 else limit
    if limit.shape != (2,) or np.isnan(limit).any() or not np.all(limit > 0.0):
        raise ParameterError(f"torque_limit must be > 0 per joint (inf for none), got {value!r}")
    return limit


class HinfController:
    """The nonlinear H∞ controller (sections 3–4), as ``exo-core``'s ``HinfController``.

    At construction the Riccati equation is solved at the rest point (x, u) = (0, 0);
    ``reset(x0)`` clears the held torque and solves at (x0, 0). ``update(x̂, q_d, q̇_d, q̈_d)``:

    1. linearize at (x̂, u_prev): A, B = ``model.jacobians(x̂, u_prev)``;
    2. P = ``hinf_care(A, B, Q, r, ρ, L)`` (the stabilizing solution is unique, so the Rust
       warm start from the last P is not mirrored: both must find the same P); on a
       ``RiccatiError`` the last valid P, K are kept (``status = "held_last_gain"``);
    3. K = BᵀP/r, e = x̂ − x_d with x_d = [q_d1, q̇_d1, q_d2, q̇_d2];
    4. u = τ_d − K e, τ_d = M(q_d)q̈_d + C(q_d, q̇_d) + G(q_d) in ``"feedforward"`` mode, 0 in
       ``"paper"`` mode (eq. 50); each joint clipped to ±``torque_limit``; u_prev = u;
    5. V = ½ eᵀ P e (the Lyapunov function of eq. 53, recorded by the simulator).

    ``balanced`` is passed to :func:`hinf_care` (SciPy's balancing: more accurate, 3× slower).
    A non-finite input gives u = 0, V = 0 and ``status = "non_finite_input"``. The Rust
    sampled-data refusal (spectral radius ≥ 1 at rest) is not mirrored:
    :meth:`sampled_spectral_radius` computes the number.
    """

    def __init__(
        self,
        model: Exoskeleton,
        Q: object,
        r: float,
        rho: float,
        dt: float = 1e-3,
        mode: str = "feedforward",
        torque_limit: object = None,
        L: object = None,
        *,
        balanced: bool = False,
    ) -> None:
        self.model = model
        self.balanced = balanced
        self.Q = _symmetric_psd("Q", Q, 4)
        for name, value in (("r", r), ("rho", rho), ("dt", dt)):
            if not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
        if mode not in ("feedforward", "paper"):
            raise ParameterError(f'mode must be "feedforward" or "paper", got {mode!r}')
        self.r, self.rho, self.dt, self.mode = float(r), float(rho), float(dt), mode
        self.torque_limit = _torque_limit(torque_limit)
        self.L = np.eye(4) if L is None else _array("L", L, (4, 4))
        self.u_prev = np.zeros(2)
        self.P, self.K = self.gain_at(np.zeros(4), np.zeros(2))
        self.V = 0.0
        self.status = "ok"

    def gain_at(self, x: object, u: object) -> tuple[np.ndarray, np.ndarray]:
        """(P, K) at the operating point (x, u); raises ``RiccatiError`` if there is none."""
        A, B = self.model.jacobians(x, u)
        P = hinf_care(A, B, self.Q, self.r, self.rho, self.L, balanced=self.balanced)
        return P, B.T @ P / self.r

    def sampled_spectral_radius(self, x: object = None, u: object = None) -> float:
        """Spectral radius of Φ − ΓK, the zero-order-hold closed loop at (x, u) (default rest)."""
        from scipy import linalg

        x = np.zeros(4) if x is None else x
        u = np.zeros(2) if u is None else u
        A, B = self.model.jacobians(x, u)
        _, K = self.gain_at(x, u)
        aug = np.zeros((6, 6))
        aug[:4, :4], aug[:4, 4:] = A * self.dt, B * self.dt
        e = linalg.expm(aug)
        return float(np.max(np.abs(np.linalg.eigvals(e[:4, :4] - e[:4, 4:] @ K))))

    def reset(self, x0: object = None) -> None:
        """u_prev = 0 and (P, K) solved at (x0, 0) (kept if that fails)."""
        self.u_prev = np.zeros(2)
        x0 = np.zeros(4) if x0 is None else np.asarray(x0, dtype=float)
        try:
            self.P, self.K = self.gain_at(x0, self.u_prev)
        except (RiccatiError, InputError):
            pass

    def feedforward(self, q_d: np.ndarray, dq_d: np.ndarray, ddq_d: np.ndarray) -> np.ndarray:
        """τ_d = M(q_d)q̈_d + C(q_d, q̇_d) + G(q_d) (eq. 33) in feedforward mode, else 0."""
        if self.mode == "paper":
            return np.zeros(2)
        return self.model.inverse_dynamics(q_d, dq_d, ddq_d)

    def update(self, x_hat: object, q_d: object, dq_d: object = None, ddq_d: object = None) -> np.ndarray:
        """The torque for the estimate x̂ and the reference point; advances u_prev, P, K, V."""
        x_hat = np.asarray(x_hat, dtype=float).reshape(4)
        q_d = np.asarray(q_d, dtype=float).reshape(2)
        dq_d = np.zeros(2) if dq_d is None else np.asarray(dq_d, dtype=float).reshape(2)
        ddq_d = np.zeros(2) if ddq_d is None else np.asarray(ddq_d, dtype=float).reshape(2)
        x_d = np.array([q_d[0], dq_d[0], q_d[1], dq_d[1]])
        if not (np.all(np.isfinite(x_hat)) and np.all(np.isfinite(x_d)) and np.all(np.isfinite(ddq_d))):
            self.u_prev = np.zeros(2)
            self.V, self.status = 0.0, "non_finite_input"
            return self.u_prev.copy()
        try:
            self.P, self.K = self.gain_at(x_hat, self.u_prev)
            self.status = "ok"
        except RiccatiError:
            self.status = "held_last_gain"
        e = x_hat - x_d
        u = np.clip(self.feedforward(q_d, dq_d, ddq_d) - self.K @ e, -self.torque_limit, self.torque_limit)
        if not np.all(np.isfinite(u)):
            u = np.zeros(2)
        self.u_prev = u
        self.V = float(0.5 * e @ self.P @ e)
        return u.copy()


def _state_derivative(model: Exoskeleton, x: tuple[float, ...], tau: tuple[float, float]) -> tuple[float, ...]:
    """ẋ = [x2, q̈1, x4, q̈2] with q̈ = M⁻¹(τ − C − G) of ``model``, on plain floats: the same
    equations as ``Exoskeleton.dynamics`` (module docstring) with the 2×2 solve written out,
    without the argument checks (the loop calls it 16 times per sample)."""
    t1, w1, t2, w2 = x
    h, m22 = model._h, model._m22
    s2, c2 = math.sin(t2), math.cos(t2)
    m11 = model._m11_const + 2.0 * h * c2
    m12 = -(m22 + h * c2)
    s12 = math.sin(t1 - t2)
    r1 = tau[0] + h * s2 * w2 * (2.0 * w1 - w2) - model._g1 * math.sin(t1) - model._g2 * s12
    r2 = tau[1] - h * s2 * w1 * w1 + model._g2 * s12
    det = m11 * m22 - m12 * m12
    return (w1, (m22 * r1 - m12 * r2) / det, w2, (m11 * r2 - m12 * r1) / det)


def rk4_step(model: Exoskeleton, x: object, u: object, d: object, dt: float, substeps: int) -> np.ndarray:
    """The state after one zero-order-hold interval: ẋ = f(x) + g(x)(u + d) with u + d held,
    classical RK4 over ``substeps`` equal steps (0 is taken as 1), as ``exo_core::plant::step``.
    ``model`` is a :class:`Exoskeleton` of this module (its equations evaluated on floats), or
    any object with ``dynamics(x, u)``."""
    tau_v = np.asarray(u, dtype=float) + np.asarray(d, dtype=float)
    if isinstance(model, Exoskeleton):
        tau = (float(tau_v[0]), float(tau_v[1]))
        f = lambda z: _state_derivative(model, z, tau)  # noqa: E731
    else:
        f = lambda z: tuple(model.dynamics(np.array(z), tau_v))  # noqa: E731
    x = tuple(float(v) for v in np.asarray(x, dtype=float))
    n = max(int(substeps), 1)
    h = dt / n
    for _ in range(n):
        k1 = f(x)
        k2 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1)))
        k3 = f(tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2)))
        k4 = f(tuple(xi + h * ki for xi, ki in zip(x, k3)))
        x = tuple(xi + (h / 6.0) * (a + 2.0 * (b + c) + e) for xi, a, b, c, e in zip(x, k1, k2, k3, k4))
    return np.array(x)


class HinfKalmanFilter:
    """The H∞ Kalman filter of section 5 (Simon 2006, ch. 11) on the exoskeleton, as
    ``exo-core``'s ``HinfKalmanFilter``.

    ``step(y, u_prev)``: the time update with the torque held over the last sample (skipped at
    the first step after construction or ``reset``: x0 is then the prior), then the measurement
    update. Time update: x̂⁻ = ``rk4_step(model, x̂, u_prev, 0, dt, substeps)`` (the estimate,
    not the true state: erratum of eq. 71), P⁻ = F P Fᵀ + Q with F = expm(A dt), A the Jacobian
    at (x̂, u_prev), symmetrized. Measurement update with D = [I − θWP⁻ + HᵀR⁻¹HP⁻]⁻¹:
    P = P⁻D, K = P Hᵀ R⁻¹ (= P⁻DHᵀR⁻¹), x̂ = x̂⁻ + K(y − Hx̂⁻), P symmetrized. With θ > 0 the
    existence condition P⁻⁻¹ − θW + HᵀR⁻¹H ≻ 0 is tested first (as I − θ CᵀWC + CᵀHᵀR⁻¹HC ≻ 0
    with P⁻ = CCᵀ, by Cholesky); when it fails that update uses θ = 0 and ``fallbacks`` counts it.
    """

    def __init__(
        self,
        model: Exoskeleton,
        dt: float,
        Q: object,
        R: object,
        theta: float = 0.0,
        W: object = None,
        H: object = None,
        x0: object = None,
        P0: object = None,
        substeps: int = 1,
    ) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ParameterError(f"dt must be finite and > 0, got {dt!r}")
        if int(substeps) < 1:
            raise ParameterError(f"substeps must be >= 1, got {substeps!r}")
        if not (math.isfinite(theta) and theta >= 0.0):
            raise ParameterError(f"theta must be finite and >= 0, got {theta!r}")
        self.model, self.dt, self.substeps, self.theta = model, float(dt), int(substeps), float(theta)
        self.Q = _symmetric_psd("Q", Q, 4)
        self.R = _symmetric_psd("R", R, 2, definite=True)
        self.W = np.eye(4) if W is None else _symmetric_psd("W", W, 4)
        self.H = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]]) if H is None else _array("H", H, (2, 4))
        self.R_inv = np.linalg.inv(self.R)
        self.x = np.zeros(4) if x0 is None else _array("x0", x0, (4,)).copy()
        self.P0 = np.eye(4) if P0 is None else _symmetric_psd("P0", P0, 4)
        self.P = self.P0.copy()
        self.fallbacks = 0
        self.primed = False
        self.status = "ok"

    def reset(self, x0: object = None) -> None:
        """Restarts from x0 (default: the current estimate) with P = P0; clears ``fallbacks``."""
        if x0 is not None:
            self.x = _array("x0", x0, (4,)).copy()
        self.P = self.P0.copy()
        self.fallbacks = 0
        self.primed = False
        self.status = "ok"

    def predict(self, u: object) -> None:
        """The nonlinear time update with the torque ``u`` held over one sample."""
        from scipy import linalg

        u = np.asarray(u, dtype=float)
        x_next = rk4_step(self.model, self.x, u, np.zeros(2), self.dt, self.substeps)
        A, _ = self.model.jacobians(self.x, u)
        F = linalg.expm(A * self.dt)
        P = F @ self.P @ F.T + self.Q
        P = 0.5 * (P + P.T)
        if not (np.all(np.isfinite(x_next)) and np.all(np.isfinite(P))):
            raise InputError("the time update produced non-finite values")
        self.x, self.P = x_next, P

    def bound_exists(self, theta: float) -> bool:
        """Whether P⁻⁻¹ − θW + HᵀR⁻¹H ≻ 0 (tested as I − θCᵀWC + CᵀHᵀR⁻¹HC ≻ 0, P⁻ = CCᵀ)."""
        try:
            C = np.linalg.cholesky(self.P)
        except np.linalg.LinAlgError:
            return False
        N = np.eye(4) - theta * C.T @ self.W @ C + C.T @ self.H.T @ self.R_inv @ self.H @ C
        try:
            np.linalg.cholesky(0.5 * (N + N.T))
        except np.linalg.LinAlgError:
            return False
        return True

    def update(self, y: object) -> str:
        """The measurement update; returns ``"nominal"`` or ``"fallback"`` (θ = 0 used)."""
        y = np.asarray(y, dtype=float).reshape(2)
        if not np.all(np.isfinite(y)):
            raise InputError("the measurement is not finite; the prediction was kept")
        if self.theta == 0.0 or self.bound_exists(self.theta):
            theta, kind = self.theta, "nominal"
        else:
            theta, kind = 0.0, "fallback"
        ht_rinv = self.H.T @ self.R_inv
        D = np.linalg.inv(np.eye(4) - theta * self.W @ self.P + ht_rinv @ self.H @ self.P)
        P_post = self.P @ D
        gain = P_post @ ht_rinv
        x = self.x + gain @ (y - self.H @ self.x)
        P = 0.5 * (P_post + P_post.T)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            raise InputError("the measurement update is numerically singular")
        self.x, self.P = x, P
        if kind == "fallback":
            self.fallbacks += 1
        return kind

    def step(self, y: object, u_prev: object) -> np.ndarray:
        """One sample as in the simulator: time update with ``u_prev`` (not at the first step
        after a reset), then the measurement update with ``y``; returns x̂."""
        predicted = True
        if self.primed:
            try:
                self.predict(u_prev)
            except (InputError, np.linalg.LinAlgError):
                predicted = False
        self.primed = True
        try:
            kind = self.update(y)
            self.status = ("ok" if kind == "nominal" else "bound_fallback") if predicted else "prediction_failed"
        except (InputError, np.linalg.LinAlgError):
            self.status = "measurement_rejected" if predicted else "prediction_failed"
        return self.x.copy()


# --- references and disturbances as plain functions of time ----------------------------------

ReferenceFn = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]
DisturbanceFn = Callable[[float], np.ndarray]


def multisine_reference(offset: object, hip: object = (), knee: object = ()) -> ReferenceFn:
    """q_j(t) = offset_j + Σ aᵢ sin(2π fᵢ t + φᵢ) with rows (aᵢ, fᵢ, φᵢ) per joint, and its
    analytic derivatives."""
    offset = np.broadcast_to(np.asarray(offset, dtype=float), (2,)).copy()
    rows = [np.asarray(c, dtype=float).reshape(-1, 3) for c in (hip, knee)]

    def at(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, dq, ddq = offset.copy(), np.zeros(2), np.zeros(2)
        for j in range(2):
            for a, f, phi in rows[j]:
                w = 2.0 * math.pi * f
                s, c = math.sin(w * t + phi), math.cos(w * t + phi)
                q[j] += a * s
                dq[j] += a * w * c
                ddq[j] -= a * w * w * s
        return q, dq, ddq

    return at


def sinusoid_reference(amplitude: object, frequency_hz: object, phase: object = 0.0, offset: object = 0.0) -> ReferenceFn:
    """q_j = offset_j + a_j sin(2π f_j t + φ_j) (each argument a number or per joint)."""
    a, f, p = (np.broadcast_to(np.asarray(v, dtype=float), (2,)) for v in (amplitude, frequency_hz, phase))
    return multisine_reference(offset, hip=[[a[0], f[0], p[0]]], knee=[[a[1], f[1], p[1]]])


def min_jerk_reference(q0: object, t_start: object, duration: object, q_target: object) -> ReferenceFn:
    """Minimum-jerk moves q_from + Δ(10s³ − 15s⁴ + 6s⁵), s = (t − t_start)/T, holding between."""
    q0 = np.asarray(q0, dtype=float)
    starts = np.atleast_1d(np.asarray(t_start, dtype=float))
    durations = np.broadcast_to(np.asarray(duration, dtype=float), starts.shape)
    targets = np.asarray(q_target, dtype=float).reshape(-1, 2)

    def at(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, zero = q0.copy(), np.zeros(2)
        for k in range(len(starts)):
            if t < starts[k]:
                break
            s = (t - starts[k]) / durations[k]
            if s >= 1.0:
                q = targets[k].copy()
                continue
            delta, T = targets[k] - q, durations[k]
            return (
                q + delta * (10 * s**3 - 15 * s**4 + 6 * s**5),
                delta * (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
                delta * (60 * s - 180 * s**2 + 120 * s**3) / T**2,
            )
        return q, zero, zero.copy()

    return at


def spline_reference(t: object, q: object, periodic: bool = False) -> ReferenceFn:
    """SciPy's C² ``CubicSpline`` through (t, q) ('periodic' or 'natural'; a natural spline is
    held at its end values outside [t₀, t_N])."""
    from scipy.interpolate import CubicSpline

    t = np.asarray(t, dtype=float)
    spline = CubicSpline(t, np.asarray(q, dtype=float), bc_type="periodic" if periodic else "natural")

    def at(s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not periodic and (s < t[0] or s > t[-1]):
            return spline(min(max(s, t[0]), t[-1])), np.zeros(2), np.zeros(2)
        return spline(s), spline(s, 1), spline(s, 2)

    return at


def step_disturbance(torque: object, t0: float, dt: float, t_end: float = math.inf) -> DisturbanceFn:
    """The mean over [t, t + dt) of ``torque`` applied on [t0, t_end)."""
    torque = np.asarray(torque, dtype=float)
    return lambda t: torque * (max(min(t + dt, t_end) - max(t, t0), 0.0) / dt)


def impulse_disturbance(area: object, t0: float, width: float, dt: float) -> DisturbanceFn:
    """The mean over [t, t + dt) of a pulse of height area/width on [t0, t0 + width)."""
    return step_disturbance(np.asarray(area, dtype=float) / width, t0, dt, t0 + width)


def sinusoid_disturbance(amplitude: object, frequency_hz: float, dt: float, phase: float = 0.0, t0: float = 0.0) -> DisturbanceFn:
    """The mean over [t, t + dt) of a·sin(2πf(s − t0) + φ) for s ≥ t0 (zero before):
    (cos(w(a − t0) + φ) − cos(w(b − t0) + φ)) / (w dt) on [a, b) = [max(t, t0), t + dt)."""
    amplitude = np.asarray(amplitude, dtype=float)
    w = 2.0 * math.pi * frequency_hz

    def at(t: float) -> np.ndarray:
        a, b = max(t, t0), t + dt
        if b <= a:
            return np.zeros(2)
        if w == 0.0:
            return amplitude * (math.sin(phase) * (b - a) / dt)
        return amplitude * ((math.cos(w * (a - t0) + phase) - math.cos(w * (b - t0) + phase)) / (w * dt))

    return at


def sum_disturbances(*parts: DisturbanceFn) -> DisturbanceFn:
    """The sum of disturbance functions."""
    return lambda t: sum((p(t) for p in parts), np.zeros(2))


# --- the simulation loop ---------------------------------------------------------------------


class ReferenceSimResult:
    """The columns of one NumPy run, one row per sample, named as ``exohinf.SimResult``'s:
    ``t`` (N,), ``x``, ``x_hat``, ``x_ref``, ``d_tilde`` (N, 4), ``u``, ``d``, ``y`` (N, 2),
    ``V`` (N,), ``control_status``, ``estimator_status`` (N,) of names, ``dt``, ``outcome``
    (``"completed"`` or ``"plant_failed"``) and, with an estimator, ``fallbacks``."""

    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    x_ref: np.ndarray
    d_tilde: np.ndarray
    u: np.ndarray
    d: np.ndarray
    y: np.ndarray
    V: np.ndarray
    control_status: np.ndarray
    estimator_status: np.ndarray

    def __init__(self, dt: float, rows: dict[str, list], outcome: str, fallbacks: int) -> None:
        self.dt, self.outcome, self.fallbacks = dt, outcome, fallbacks
        for key, values in rows.items():
            setattr(self, key, np.array(values, dtype=object if "status" in key else float))

    def __len__(self) -> int:
        return len(self.t)


def simulate(
    plant: Exoskeleton,
    controller: HinfController,
    reference_fn: ReferenceFn,
    duration: float,
    estimator: Optional[HinfKalmanFilter] = None,
    x0: object = None,
    dt: float | None = None,
    substeps: int = 4,
    x_hat0: object = None,
    disturbance_fn: DisturbanceFn | None = None,
    noise: object = None,
    delay: int = 0,
) -> ReferenceSimResult:
    """The closed loop of ``exo_sim::run``, sample by sample (k = 0 … round(duration/dt) − 1,
    t = k·dt):

    1. measured = the plant state plus the angle noise ``noise[k]`` (an (N, 2) array given by
       the caller, e.g. recovered from a Rust run as ``y − x[:, [0, 2]]``; default none) on θ1
       and θ2, through a delay line of ``delay`` samples (the first value fills it); y = its
       angles;
    2. x̂ = ``estimator.step(y, u_prev)`` (u_prev = the last sample's torque, 0 at the first), or
       the measured state without an estimator;
    3. u = ``controller.update(x̂, *reference_fn(t))``;
    4. d = ``disturbance_fn(t)``: the torque held over [t, t + dt) (default 0);
       d̃ = g_plant(x)·d is recorded;
    5. the plant is integrated by ``rk4_step(plant, x, u, d, dt, substeps)``.

    The row of sample k holds t, x (before the step), x̂, x_ref = reference state, u, d, d̃, y
    and V = the controller's ½eᵀPe. The controller and estimator are reset to ``x_hat0``
    (default ``x0``, itself defaulting to the reference state at t = 0) and changed in place.
    """
    dt = controller.dt if dt is None else float(dt)
    n = int(round(duration / dt))
    if x0 is None:
        q, dq, _ = reference_fn(0.0)
        x0 = np.array([q[0], dq[0], q[1], dq[1]])
    x = np.asarray(x0, dtype=float).copy()
    x_hat0 = x.copy() if x_hat0 is None else np.asarray(x_hat0, dtype=float)
    noise = np.zeros((n, 2)) if noise is None else np.asarray(noise, dtype=float)
    if estimator is not None:
        estimator.reset(x_hat0)
    controller.reset(x_hat0)
    line: deque[np.ndarray] = deque()
    rows: dict[str, list] = {k: [] for k in ("t", "x", "x_hat", "x_ref", "u", "d", "d_tilde", "y", "V")}
    rows["control_status"], rows["estimator_status"] = [], []
    u_prev = np.zeros(2)
    outcome = "completed"
    for k in range(n):
        t = k * dt
        sample = x + np.array([noise[k, 0], 0.0, noise[k, 1], 0.0])
        if not line:
            line.extend([sample] * delay)
        line.append(sample)
        measured = line.popleft()
        y = measured[[0, 2]]
        if estimator is not None:
            x_hat = estimator.step(y, u_prev)
            estimator_status = estimator.status
        else:
            x_hat, estimator_status = measured, "ok"
        q, dq, ddq = reference_fn(t)
        u = controller.update(x_hat, q, dq, ddq)
        d = np.zeros(2) if disturbance_fn is None else np.asarray(disturbance_fn(t), dtype=float)
        try:
            d_tilde = plant.input_matrix(x) @ d
            x_next = rk4_step(plant, x, u, d, dt, substeps)
        except InputError:
            outcome = "plant_failed"
            break
        if not np.all(np.isfinite(x_next)):
            outcome = "plant_failed"
            break
        for key, value in (
            ("t", t), ("x", x), ("x_hat", x_hat), ("x_ref", [q[0], dq[0], q[1], dq[1]]), ("u", u),
            ("d", d), ("d_tilde", d_tilde), ("y", y), ("V", controller.V),
            ("control_status", controller.status), ("estimator_status", estimator_status),
        ):
            rows[key].append(value)
        x, u_prev = x_next, u
    fallbacks = estimator.fallbacks if estimator is not None else 0
    return ReferenceSimResult(dt, rows, outcome, fallbacks)
