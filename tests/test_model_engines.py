"""The reference model against an independent rigid-body engine (Pinocchio).

Pinocchio builds the same planar chain in the x–y plane, gravity along −y: a revolute hip joint
about z turning the thigh by θ1 (from the downward vertical: the thigh hangs along −y at θ1 = 0),
a knee joint at l1 along the thigh, each link's mass at its centre of mass (d1 along the thigh,
d2 along the shank) with inertia I about the z axis through it. The knee is built two ways:

* ``"rz-mapped"``: a joint about +z with value −θ2, so q_pin = S q, v_pin = S q̇, τ = S τ_pin with
  S = diag(1, −1). This is how a knee motor maps: τ2 = −τ_knee.
* ``"minus-z"``: a joint about −z with value θ2 directly (S = I).

Either way the shank's absolute angle is θ1 − θ2, as in the paper.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exohinf import reference as ref
from numerics import rel_err

pin = pytest.importorskip("pinocchio")

PARAMS = {
    "default": ref.ExoParams.default(),
    "arbitrary": ref.ExoParams(
        m1=2.0, m2=3.0, l1=0.5, l2=0.7, d1=0.2, d2=0.45, I1=0.05, I2=0.09, g=9.81
    ),
}


class PinocchioChain:
    """Pinocchio model of the exoskeleton, evaluated in the paper's coordinates."""

    def __init__(self, params: ref.ExoParams, knee: str) -> None:
        model = pin.Model()
        model.gravity.linear = np.array([0.0, -params.g, 0.0])
        hip = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "hip")
        model.appendBodyToJoint(
            hip,
            pin.Inertia(params.m1, np.array([0.0, -params.d1, 0.0]), np.diag([params.I1] * 3)),
            pin.SE3.Identity(),
        )
        if knee == "rz-mapped":
            knee_joint, sign = pin.JointModelRZ(), -1.0
        else:
            knee_joint, sign = pin.JointModelRevoluteUnaligned(np.array([0.0, 0.0, -1.0])), 1.0
        knee_id = model.addJoint(
            hip, knee_joint, pin.SE3(np.eye(3), np.array([0.0, -params.l1, 0.0])), "knee"
        )
        model.appendBodyToJoint(
            knee_id,
            pin.Inertia(params.m2, np.array([0.0, -params.d2, 0.0]), np.diag([params.I2] * 3)),
            pin.SE3.Identity(),
        )
        self.model, self.data = model, model.createData()
        self.S = np.diag([1.0, sign])  # q_pin = S q, and τ = S τ_pin (S = S⁻¹ = Sᵀ)
        # Pinocchio's potential is m g y with y from the hip; eqs. 1–2 measure y from the foot.
        self.potential_offset = (params.m1 + params.m2) * params.g * (params.l1 + params.l2)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        upper = np.triu(pin.crba(self.model, self.data, self.S @ q))  # crba fills the upper part
        return self.S @ (upper + np.triu(upper, 1).T) @ self.S

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C + G: inverse dynamics at zero acceleration."""
        return self.S @ pin.rnea(self.model, self.data, self.S @ q, self.S @ dq, np.zeros(2))

    def gravity(self, q: np.ndarray) -> np.ndarray:
        return self.S @ pin.computeGeneralizedGravity(self.model, self.data, self.S @ q)

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return self.S @ pin.aba(self.model, self.data, self.S @ q, self.S @ dq, self.S @ tau)

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A, B of ẋ = [q̇1, q̈1, q̇2, q̈2] from Pinocchio's analytical ABA derivatives."""
        S = self.S
        q, dq = x[[0, 2]], x[[1, 3]]
        ddq_dq, ddq_dv, ddq_dtau = pin.computeABADerivatives(
            self.model, self.data, S @ q, S @ dq, S @ u
        )
        A = np.zeros((4, 4))
        A[0, 1] = A[2, 3] = 1.0
        A[np.ix_([1, 3], [0, 2])] = S @ ddq_dq @ S
        A[np.ix_([1, 3], [1, 3])] = S @ ddq_dv @ S
        B = np.zeros((4, 2))
        B[[1, 3], :] = S @ np.asarray(ddq_dtau) @ S
        return A, B

    def energy(self, x: np.ndarray) -> float:
        q, dq = self.S @ x[[0, 2]], self.S @ x[[1, 3]]
        kinetic = pin.computeKineticEnergy(self.model, self.data, q, dq)
        potential = pin.computePotentialEnergy(self.model, self.data, q)
        return kinetic + potential + self.potential_offset


@pytest.fixture(
    params=[(p, k) for p in sorted(PARAMS) for k in ("rz-mapped", "minus-z")],
    ids=lambda pk: f"{pk[0]}-{pk[1]}",
)
def pair(request: pytest.FixtureRequest) -> tuple[ref.Exoskeleton, PinocchioChain]:
    params_name, knee = request.param
    params = PARAMS[params_name]
    return ref.Exoskeleton(params), PinocchioChain(params, knee)




def random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n states (angles in [−π, π], rates in [−8, 8] rad/s) and inputs in [−80, 80] N·m."""
    x = rng.uniform(-1.0, 1.0, size=(n, 4)) * np.array([math.pi, 8.0, math.pi, 8.0])
    u = rng.uniform(-80.0, 80.0, size=(n, 2))
    return x, u


def test_reference_matches_pinocchio(pair: tuple[ref.Exoskeleton, PinocchioChain]) -> None:
    """M (crba), C + G (rnea, q̈ = 0), G, q̈ (aba) and the energy agree at 300 random states."""
    model, chain = pair
    rng = np.random.default_rng(11)
    worst = dict.fromkeys(("M", "C+G", "G", "aba", "energy"), 0.0)
    for x, u in zip(*random_states(rng, 300)):
        q, dq = x[[0, 2]], x[[1, 3]]
        worst["M"] = max(worst["M"], rel_err(model.mass_matrix(q), chain.mass_matrix(q)))
        worst["C+G"] = max(
            worst["C+G"],
            rel_err(model.coriolis(q, dq) + model.gravity(q), chain.bias(q, dq)),
        )
        worst["G"] = max(worst["G"], rel_err(model.gravity(q), chain.gravity(q)))
        ddq, ddq_pin = model.forward_dynamics(q, dq, u), chain.forward_dynamics(q, dq, u)
        worst["aba"] = max(worst["aba"], rel_err(ddq, ddq_pin))
        worst["energy"] = max(worst["energy"], rel_err(model.energy(x), chain.energy(x)))
    assert max(worst.values()) <= 1e-12, worst


def test_jacobians_match_pinocchio_aba_derivatives(
    pair: tuple[ref.Exoskeleton, PinocchioChain],
) -> None:
    """The closed-form A, B equal Pinocchio's analytical ABA derivatives at 300 random states."""
    model, chain = pair
    rng = np.random.default_rng(12)
    worst_a = worst_b = 0.0
    for x, u in zip(*random_states(rng, 300)):
        A, B = model.jacobians(x, u)
        A_pin, B_pin = chain.jacobians(x, u)
        worst_a = max(worst_a, rel_err(A, A_pin))
        worst_b = max(worst_b, rel_err(B, B_pin))
    assert worst_a <= 1e-12
    assert worst_b <= 1e-12


def test_knee_torque_sign() -> None:
    """A positive motor torque about +z at the knee (turning the shank like a positive θ1) is
    τ2 = −τ_knee: applied alone at rest, it accelerates θ1 − θ2 positively."""
    params = PARAMS["default"]
    model = ref.Exoskeleton(params)
    chain = PinocchioChain(params, "rz-mapped")
    q, dq = np.zeros(2), np.zeros(2)
    tau_knee = 5.0
    ddq_pin = pin.aba(chain.model, chain.data, q, dq, np.array([0.0, tau_knee]))
    ddq = model.forward_dynamics(q, dq, np.array([0.0, -tau_knee]))
    assert ddq[0] == pytest.approx(ddq_pin[0], rel=1e-12)
    assert ddq[1] == pytest.approx(-ddq_pin[1], rel=1e-12)
    assert ddq[0] - ddq[1] > 0.0  # the shank's absolute angle θ1 − θ2 speeds up
