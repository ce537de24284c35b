"""Checks of the NumPy reference model (``exohinf.reference``) against independent derivations.

The reference is the oracle of every other test, so here it is checked against: central finite
differences, a SymPy derivation from the Lagrangian, the physics (M symmetric positive definite,
energy conserved), and the Winter (2009) anthropometric tables. A last test documents why the
project deviates from the printed paper: the printed model does not conserve energy.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from exohinf import reference as ref
from numerics import rel_err
from exohinf._errors import InputError, ParameterError

FIELDS = ("m1", "m2", "l1", "l2", "d1", "d2", "I1", "I2", "g")

PARAMS = {
    "default": ref.ExoParams.default(),
    "small-heavy-exo": ref.ExoParams.from_anthropometrics(55.0, 1.55, 4.0, 3.0),
    "arbitrary": ref.ExoParams(
        m1=2.0, m2=3.0, l1=0.5, l2=0.7, d1=0.2, d2=0.45, I1=0.05, I2=0.09, g=9.81
    ),
}


@pytest.fixture(params=sorted(PARAMS))
def params(request: pytest.FixtureRequest) -> ref.ExoParams:
    return PARAMS[request.param]


def random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n states (angles in [−π, π], rates in [−8, 8] rad/s) and inputs in [−80, 80] N·m."""
    x = rng.uniform(-1.0, 1.0, size=(n, 4)) * np.array([math.pi, 8.0, math.pi, 8.0])
    u = rng.uniform(-80.0, 80.0, size=(n, 2))
    return x, u




# ---------------------------------------------------------------------------------------------
# Jacobians
# ---------------------------------------------------------------------------------------------


def test_jacobians_match_finite_differences(params: ref.ExoParams) -> None:
    """A and B against 4th-order central differences (5-point stencil) at 200 random states."""
    model = ref.Exoskeleton(params)
    rng = np.random.default_rng(1)
    step = 3e-4  # truncation ~ step⁴·|f⁽⁵⁾|/30 and round-off ~ eps·|f|/step, both ≲ 1e-11·|f|
    worst_a = worst_b = 0.0
    for x, u in zip(*random_states(rng, 200)):
        A, B = model.jacobians(x, u)
        A_fd = np.empty((4, 4))
        for j in range(4):
            e = np.zeros(4)
            e[j] = step
            A_fd[:, j] = (
                -model.dynamics(x + 2 * e, u)
                + 8 * model.dynamics(x + e, u)
                - 8 * model.dynamics(x - e, u)
                + model.dynamics(x - 2 * e, u)
            ) / (12 * step)
        B_fd = np.empty((4, 2))
        for j in range(2):
            e = np.zeros(2)
            e[j] = 1.0  # ẋ is affine in u: the central difference is exact up to round-off
            B_fd[:, j] = (model.dynamics(x, u + e) - model.dynamics(x, u - e)) / 2.0
        worst_a = max(worst_a, rel_err(A, A_fd))
        worst_b = max(worst_b, rel_err(B, B_fd))
    assert worst_a <= 1e-9
    assert worst_b <= 1e-12


def _lagrangian_model() -> dict[str, object]:
    """M, C, G, E and ∇x(f + g u) derived with SymPy from the Lagrangian, as NumPy functions.

    Positions from the paper's eqs. 1–2; kinetic energy ½ m v² + ½ I ω² with ω = θ̇1 for the
    thigh and θ̇1 − θ̇2 for the shank; Euler–Lagrange d/dt ∂L/∂q̇ − ∂L/∂q = τ.
    """
    t1, t2, w1, w2, u1, u2 = sp.symbols("theta1 theta2 dtheta1 dtheta2 u1 u2", real=True)
    m1, m2, l1, l2, d1, d2, I1, I2, g = sp.symbols(FIELDS, positive=True)
    q, dq = sp.Matrix([t1, t2]), sp.Matrix([w1, w2])
    p1 = sp.Matrix([d1 * sp.sin(t1), (l1 + l2) - d1 * sp.cos(t1)])
    p2 = sp.Matrix(
        [
            l1 * sp.sin(t1) + d2 * sp.sin(t1 - t2),
            (l1 + l2) - l1 * sp.cos(t1) - d2 * sp.cos(t1 - t2),
        ]
    )
    v1, v2 = p1.jacobian(q) * dq, p2.jacobian(q) * dq
    kinetic = (
        sp.Rational(1, 2) * m1 * v1.dot(v1)
        + sp.Rational(1, 2) * I1 * w1**2
        + sp.Rational(1, 2) * m2 * v2.dot(v2)
        + sp.Rational(1, 2) * I2 * (w1 - w2) ** 2
    )
    potential = m1 * g * p1[1] + m2 * g * p2[1]
    lag = kinetic - potential
    dl_ddq = sp.Matrix([sp.diff(lag, w) for w in dq])
    mass = sp.simplify(dl_ddq.jacobian(dq))
    # d/dt ∂L/∂q̇ = M q̈ + (∂/∂q ∂L/∂q̇) q̇; the second part minus ∂L/∂q|_(g=0) is C.
    gravity = sp.simplify(sp.Matrix([sp.diff(potential, s) for s in q]))
    coriolis = sp.simplify(
        dl_ddq.jacobian(q) * dq - sp.Matrix([sp.diff(kinetic, s) for s in q])
    )
    accel = mass.LUsolve(sp.Matrix([u1, u2]) - coriolis - gravity)
    state = sp.Matrix([t1, w1, t2, w2])
    rhs = sp.Matrix([w1, accel[0], w2, accel[1]])
    jac_a = rhs.jacobian(state)
    jac_b = rhs.jacobian(sp.Matrix([u1, u2]))
    args = (t1, w1, t2, w2, u1, u2, *sp.symbols(FIELDS, positive=True))
    return {
        name: sp.lambdify(args, expr, modules="numpy")
        for name, expr in {
            "M": mass,
            "C": coriolis,
            "G": gravity,
            "E": kinetic + potential,
            "A": jac_a,
            "B": jac_b,
        }.items()
    }


@pytest.fixture(scope="module")
def lagrangian() -> dict[str, object]:
    return _lagrangian_model()


def test_model_matches_lagrangian(params: ref.ExoParams, lagrangian: dict) -> None:
    """M, C, G and the energy equal the SymPy Lagrangian derivation at 100 random states."""
    model = ref.Exoskeleton(params)
    values = [params.as_dict()[f] for f in FIELDS]
    rng = np.random.default_rng(2)
    worst = dict.fromkeys("MCGE", 0.0)
    for x, u in zip(*random_states(rng, 100)):
        q, dq = x[[0, 2]], x[[1, 3]]
        args = (*x, *u, *values)
        worst["M"] = max(worst["M"], rel_err(model.mass_matrix(q), lagrangian["M"](*args)))
        worst["C"] = max(
            worst["C"], rel_err(model.coriolis(q, dq), np.ravel(lagrangian["C"](*args)))
        )
        worst["G"] = max(worst["G"], rel_err(model.gravity(q), np.ravel(lagrangian["G"](*args))))
        worst["E"] = max(worst["E"], rel_err(model.energy(x), lagrangian["E"](*args)))
    assert max(worst.values()) <= 1e-12, worst


def test_jacobians_match_lagrangian(params: ref.ExoParams, lagrangian: dict) -> None:
    """The closed-form A, B equal the symbolic ∇x(f + g u), ∇u(f + g u) at 100 random states."""
    model = ref.Exoskeleton(params)
    values = [params.as_dict()[f] for f in FIELDS]
    rng = np.random.default_rng(3)
    worst_a = worst_b = 0.0
    for x, u in zip(*random_states(rng, 100)):
        A, B = model.jacobians(x, u)
        args = (*x, *u, *values)
        worst_a = max(worst_a, rel_err(A, lagrangian["A"](*args)))
        worst_b = max(worst_b, rel_err(B, lagrangian["B"](*args)))
    assert worst_a <= 1e-12
    assert worst_b <= 1e-12


# ---------------------------------------------------------------------------------------------
# Structure and physics
# ---------------------------------------------------------------------------------------------


def test_mass_matrix_symmetric_positive_definite(params: ref.ExoParams) -> None:
    """M(θ2) is exactly symmetric, positive definite on a θ2 grid, with the closed-form det."""
    model = ref.Exoskeleton(params)
    p = params
    h = p.m2 * p.l1 * p.d2
    m22 = p.I2 + p.m2 * p.d2**2
    lower_bound = m22 * (p.I1 + p.m1 * p.d1**2 + p.m2 * p.l1**2) - h**2  # det at cos²θ2 = 1
    assert lower_bound > 0.0
    min_eig = math.inf
    for theta2 in np.linspace(-math.pi, math.pi, 721):
        M = model.mass_matrix([0.4, theta2])
        assert M[0, 1] == M[1, 0]
        det = m22 * (p.I1 + p.m1 * p.d1**2 + p.m2 * p.l1**2) - (h * math.cos(theta2)) ** 2
        assert np.linalg.det(M) == pytest.approx(det, rel=1e-12)
        min_eig = min(min_eig, np.linalg.eigvalsh(M)[0])
    assert min_eig > 0.0


def test_state_space_form_is_consistent(params: ref.ExoParams) -> None:
    """dynamics = drift + input_matrix·u; B = input_matrix; forward ∘ inverse dynamics = id."""
    model = ref.Exoskeleton(params)
    rng = np.random.default_rng(4)
    worst = 0.0
    for x, u in zip(*random_states(rng, 200)):
        q, dq = x[[0, 2]], x[[1, 3]]
        g_x = model.input_matrix(x)
        assert np.all(g_x[[0, 2], :] == 0.0)
        drift = model.drift(x)
        assert drift[0] == x[1] and drift[2] == x[3]
        worst = max(worst, rel_err(model.dynamics(x, u), drift + g_x @ u))
        worst = max(worst, rel_err(model.jacobians(x, u)[1], g_x))
        worst = max(worst, rel_err(g_x[[1, 3], :] @ model.mass_matrix(q), np.eye(2)))
        ddq = rng.uniform(-50.0, 50.0, size=2)
        tau = model.inverse_dynamics(q, dq, ddq)
        worst = max(worst, rel_err(model.forward_dynamics(q, dq, tau), ddq))
    assert worst <= 1e-12


INITIAL_STATES = [
    np.array([0.5, 0.0, 0.3, 0.0]),  # released from rest, mild swing
    np.array([1.2, 3.0, 1.5, -4.0]),  # large, fast swing (chaotic double pendulum)
    np.array([math.pi - 0.1, 0.0, -2.0, 1.0]),  # near the inverted position
]


def _integrate(rhs: Callable[[float, np.ndarray], np.ndarray], x0: np.ndarray, t_end: float):
    """DOP853, rtol 1e-11, atol 1e-12, sampled at 501 points."""
    return solve_ivp(
        rhs,
        (0.0, t_end),
        x0,
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
        t_eval=np.linspace(0.0, t_end, 501),
    )


@pytest.mark.parametrize("x0", INITIAL_STATES, ids=["mild", "fast", "near-inverted"])
def test_energy_conserved_without_torque(x0: np.ndarray) -> None:
    """τ = 0: total energy stays within 1e-8·(m1 + m2)·g·(l1 + l2) over 10 s (DOP853)."""
    params = ref.ExoParams.default()
    model = ref.Exoskeleton(params)
    zero = np.zeros(2)
    sol = _integrate(lambda t, x: model.dynamics(x, zero), x0, 10.0)
    assert sol.status == 0
    energy = np.array([model.energy(x) for x in sol.y.T])
    scale = (params.m1 + params.m2) * params.g * (params.l1 + params.l2)
    assert np.max(np.abs(energy - energy[0])) <= 1e-8 * scale


def test_printed_model_violates_energy_conservation() -> None:
    """Why the project deviates from the paper: the printed model (eqs. 24, 26, 27) integrated
    the same way, unforced, changes the mechanism's energy by tens of joules within 1 s (about
    64 J from this state), where the correct model keeps it to ~1e-10 J."""
    params = ref.ExoParams.default()
    correct, printed = ref.Exoskeleton(params), ref.PrintedModel(params)
    zero = np.zeros(2)
    x0 = INITIAL_STATES[0]
    drift = {}
    for name, model in (("correct", correct), ("printed", printed)):
        sol = _integrate(lambda t, x: model.dynamics(x, zero), x0, 1.0)
        drift[name] = np.max(np.abs([correct.energy(x) - correct.energy(x0) for x in sol.y.T]))
    assert drift["printed"] >= 10.0
    assert drift["printed"] >= 1e9 * drift["correct"]
    M = printed.mass_matrix([0.0, 0.3])
    assert abs(M[0, 1] - M[1, 0]) > 0.1  # the printed M is not symmetric


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------


def _with(field: str, value: object) -> dict[str, Any]:
    values: dict[str, Any] = dict(PARAMS["arbitrary"].as_dict())
    values[field] = value
    return values


BAD_VALUES = [
    (field, value)
    for field in ("m1", "m2", "l1", "l2", "d1", "d2", "I1", "I2")
    for value in (0.0, -1.0, math.nan, math.inf, "heavy")
] + [("g", -9.81), ("g", math.nan), ("g", math.inf), ("g", None), ("d1", 0.5000001)]


@pytest.mark.parametrize(("field", "value"), BAD_VALUES)
def test_invalid_parameter_raises(field: str, value: object) -> None:
    """Every field out of range raises ParameterError naming that field (d1 > l1 = 0.5 too)."""
    with pytest.raises(ParameterError, match=rf"^{field} ") as info:
        ref.ExoParams(**_with(field, value))
    assert isinstance(info.value, ValueError)


def test_boundary_parameters_are_accepted() -> None:
    """d1 = l1 and g = 0 are allowed; integers are stored as floats."""
    p = ref.ExoParams(**{**_with("d1", 0.5), "g": 0})
    assert (p.d1, p.g) == (0.5, 0.0)
    assert isinstance(p.g, float)
    assert ref.Exoskeleton(p).gravity([1.0, 2.0]).tolist() == [0.0, 0.0]


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"body_mass": 0.0, "height": 1.75}, "body_mass"),
        ({"body_mass": 75.0, "height": -1.0}, "height"),
        ({"body_mass": 75.0, "height": math.nan}, "height"),
        ({"body_mass": 75.0, "height": 1.75, "exo_thigh_mass": -0.1}, "exo_thigh_mass"),
        ({"body_mass": 75.0, "height": 1.75, "exo_shank_mass": math.inf}, "exo_shank_mass"),
        ({"body_mass": 75.0, "height": 1.75, "g": -1.0}, "g"),
    ],
)
def test_invalid_anthropometrics_raise(kwargs: dict, name: str) -> None:
    with pytest.raises(ParameterError, match=rf"^{name} "):
        ref.ExoParams.from_anthropometrics(**kwargs)


def test_default_parameters_follow_winter() -> None:
    """default() = 75 kg, 1.75 m (Winter 2009, table 4.1) with 1.5 kg and 1.0 kg uniform links."""
    p = ref.ExoParams.default()
    assert p.as_dict() == ref.ExoParams.from_anthropometrics(75.0, 1.75, 1.5, 1.0).as_dict()
    assert p.l1 == pytest.approx(0.42875, rel=1e-15)  # 0.245 · 1.75
    assert p.l2 == pytest.approx(0.4305, rel=1e-15)  # 0.246 · 1.75
    assert p.m1 == pytest.approx(9.0, rel=1e-15)  # 0.100 · 75 + 1.5
    assert p.m2 == pytest.approx(5.575, rel=1e-15)  # 0.061 · 75 + 1.0
    assert p.g == 9.81
    # Combined centre of mass: (segment moment + rod moment) / total mass.
    assert p.d1 == pytest.approx((7.5 * 0.433 * 0.42875 + 1.5 * 0.42875 / 2) / 9.0, rel=1e-14)
    assert p.d2 == pytest.approx((4.575 * 0.606 * 0.4305 + 1.0 * 0.4305 / 2) / 5.575, rel=1e-14)
    # Checked through the inertia about the proximal joint, which adds without cross terms:
    # segment m (k² + c²) plus rod m L²/3, and equals I + m d² of the combined link.
    hip = 7.5 * ((0.323 * 0.42875) ** 2 + (0.433 * 0.42875) ** 2) + 1.5 * 0.42875**2 / 3
    knee = 4.575 * ((0.416 * 0.4305) ** 2 + (0.606 * 0.4305) ** 2) + 1.0 * 0.4305**2 / 3
    assert p.I1 + p.m1 * p.d1**2 == pytest.approx(hip, rel=1e-14)
    assert p.I2 + p.m2 * p.d2**2 == pytest.approx(knee, rel=1e-14)
    assert (p.I1, p.I2) == pytest.approx((0.16784813, 0.16388478), rel=1e-7)


def test_anthropometrics_without_exoskeleton_are_winter_segments() -> None:
    p = ref.ExoParams.from_anthropometrics(80.0, 1.8, exo_thigh_mass=0.0, exo_shank_mass=0.0)
    l1, l2 = 0.245 * 1.8, 0.246 * 1.8
    expected = {
        "m1": 8.0,
        "m2": 0.061 * 80.0,
        "l1": l1,
        "l2": l2,
        "d1": 0.433 * l1,
        "d2": 0.606 * l2,
        "I1": 8.0 * (0.323 * l1) ** 2,
        "I2": 0.061 * 80.0 * (0.416 * l2) ** 2,
        "g": 9.81,
    }
    assert p.as_dict() == pytest.approx(expected, rel=1e-14)


# ---------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------


NAN, INF = math.nan, math.inf
INVALID_INPUTS = [
    ("mass_matrix", ([0.0, 0.0, 0.0],), r"q must have shape \(2,\), got shape \(3,\)"),
    ("coriolis", ([0.0, 0.0], [[1.0, 2.0]]), r"dq must have shape \(2,\), got shape \(1, 2\)"),
    ("gravity", ([0.0, NAN],), r"q must be finite, got \[0.0, nan\]"),
    ("drift", (np.zeros(2),), r"x must have shape \(4,\), got shape \(2,\)"),
    ("input_matrix", (["a", 0, 0, 0],), r"x must be a float array of shape \(4,\), got list"),
    ("dynamics", (np.zeros(4), [INF, 0.0]), r"u must be finite, got \[inf, 0.0\]"),
    ("jacobians", (np.zeros(4), 3.0), r"u must have shape \(2,\), got shape \(\)"),
    ("energy", (np.zeros((4, 1)),), r"x must have shape \(4,\), got shape \(4, 1\)"),
    ("inverse_dynamics", ([0, 0], [0, 0], [0, 0, 0]), r"ddq must have shape \(2,\)"),
    ("forward_dynamics", ([0, 0], [0, 0], [0, NAN]), r"tau must be finite"),
]


@pytest.mark.parametrize(("method", "args", "message"), INVALID_INPUTS)
def test_invalid_inputs_raise(method: str, args: tuple, message: str) -> None:
    """Wrong shapes and non-finite values raise InputError naming the argument and shapes."""
    model = ref.Exoskeleton(ref.ExoParams.default())
    with pytest.raises(InputError, match=message) as info:
        getattr(model, method)(*args)
    assert isinstance(info.value, ValueError)


def test_energy_at_rest_is_potential_energy_above_the_foot() -> None:
    """Hanging at rest the heights are l1 + l2 − d1 and l2 − d2 (eqs. 1–2 at θ = 0)."""
    p = ref.ExoParams.default()
    model = ref.Exoskeleton(p)
    expected = p.g * (p.m1 * (p.l1 + p.l2 - p.d1) + p.m2 * (p.l2 - p.d2))
    assert model.energy([0.0, 0.0, 0.0, 0.0]) == pytest.approx(expected, rel=1e-14)
    assert model.energy([0.0, 1.0, 0.0, 1.0]) - expected == pytest.approx(
        0.5 * (p.I1 + p.m1 * p.d1**2 + p.m2 * p.l1**2), rel=1e-12
    )  # θ̇1 = θ̇2: the shank translates with the knee (m2 l1²) without rotating


# ---------------------------------------------------------------------------------------------
# The Rust core against this reference (runs once the extension is built)
# ---------------------------------------------------------------------------------------------


def test_rust_matches_reference() -> None:
    """Every method of exohinf.Exoskeleton equals the reference at 1000 random states."""
    pytest.importorskip("exohinf._exohinf")
    import exohinf

    rust_params = exohinf.ExoParams.default()
    reference_params = ref.ExoParams.default()
    for field in FIELDS:
        assert getattr(rust_params, field) == pytest.approx(
            getattr(reference_params, field), rel=1e-15
        ), field
    rust = exohinf.Exoskeleton(rust_params)
    oracle = ref.Exoskeleton(reference_params)
    rng = np.random.default_rng(5)
    worst: dict[str, float] = {}

    def check(name: str, actual: npt.ArrayLike, expected: npt.ArrayLike) -> None:
        worst[name] = max(worst.get(name, 0.0), rel_err(actual, expected))

    for x, u in zip(*random_states(rng, 1000)):
        q, dq = x[[0, 2]], x[[1, 3]]
        ddq = rng.uniform(-50.0, 50.0, size=2)
        check("mass_matrix", rust.mass_matrix(q), oracle.mass_matrix(q))
        check("coriolis", rust.coriolis(q, dq), oracle.coriolis(q, dq))
        check("gravity", rust.gravity(q), oracle.gravity(q))
        check("drift", rust.drift(x), oracle.drift(x))
        check("input_matrix", rust.input_matrix(x), oracle.input_matrix(x))
        check("dynamics", rust.dynamics(x, u), oracle.dynamics(x, u))
        (A, B), (A_ref, B_ref) = rust.jacobians(x, u), oracle.jacobians(x, u)
        check("jacobians.A", A, A_ref)
        check("jacobians.B", B, B_ref)
        check("energy", rust.energy(x), oracle.energy(x))
        check(
            "inverse_dynamics",
            rust.inverse_dynamics(q, dq, ddq),
            oracle.inverse_dynamics(q, dq, ddq),
        )
        check(
            "forward_dynamics", rust.forward_dynamics(q, dq, u), oracle.forward_dynamics(q, dq, u)
        )
    assert max(worst.values()) <= 1e-12, worst
