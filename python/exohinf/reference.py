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
