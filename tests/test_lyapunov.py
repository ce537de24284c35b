"""The paper's section 4 checked numerically on simulated runs: the H∞ tracking inequality
(eq. 68) and where the Lyapunov function V = ½eᵀPe (eq. 53) decreases.

The paper proves, for ė = Ae + Bu + Ld̃ (eq. 52, L = I) with *constant* (A, B), a P solving
eq. 58 and u = −Ke (eq. 59), that V̇ ≤ −½‖e‖²_Q + ½ρ²‖d̃‖² (eq. 67) and so

    2V(T) + ∫₀ᵀ ‖e‖²_Q dt ≤ 2V(0) + ρ² ∫₀ᵀ ‖d̃‖² dt.                           (68)

The implemented loop differs from the proof's assumptions in three ways: (A, B) and so P change
every sample (V jumps by ½eᵀ(P_{k+1} − P_k)e between samples, which the proof ignores); the
torque is u = τ_d − Ke with the model feedforward τ_d (the "feedforward" mode); and the
control is sampled with a zero-order hold. So what d̃ *is* decides whether eq. 68 is a theorem
or a claim. Two forms are computed, sampled at dt (rectangle sums over the N − 1 intervals):

* **external d̃** (form A): d̃ = g(x)·d, the external torques mapped into the state equation,
  recorded by the simulator (``SimResult.d_tilde``); e = x − x_d the true error. This is the
  engineering claim "the loop attenuates external torques by ρ". Nothing proves it here: the
  linearization error, the reference dynamics, the model mismatch and the sampling are left out
  of d̃. Measured: it holds with a wide margin (ratio ≤ 0.5) for the feedforward law on the
  nominal model, with and without disturbances, initial offsets, the H∞ filter; it *fails* for the
  paper's pure feedback law (eq. 50) on gait, whose steady tracking error is driven by the
  reference dynamics (the paper's d₂ of eq. 45), not by an external torque, and for a plant whose
  parameters differ from the model's.
* **total d̃** (form B): everything the controller's linearization does not explain,
  d̃_k = (ê_{k+1} − ê_k)/dt − A_k ê_k − B_k (u_k − τ_d,k), with ê = x̂ − x_d the error the
  controller sees, (A_k, B_k) its own linearization at (x̂_k, u_{k−1}) (from the Rust model) and
  τ_d,k the feedforward (0 in paper mode). This is the paper's d̃ (d₃ − d₂ of eq. 48) made
  concrete. With it, the sampled form of eq. 67 is an identity up to two computable terms,

      (V_{k+1} − V_k)/dt = −½‖ê_k‖²_Q − ½‖Pê_k/ρ − ρd̃_k‖² + ½ρ²‖d̃_k‖²
                           + ½ ê_{k+1}ᵀ(P_{k+1} − P_k)ê_{k+1}/dt + ½ dt ė_kᵀ P_k ė_k,

  (ė_k the forward difference; no saturation in these runs), so V can rise only where
  ρ²‖d̃‖² ≥ ‖ê‖²_Q − tol_k with tol_k = ê_{k+1}ᵀ(P_{k+1} − P_k)ê_{k+1}/dt + dt ė_kᵀP_kė_k. The
  tests check that identity sample by sample (a check of the decomposition, the P_k being
  replayed through the Rust controller), eq. 68 in this form, and where V rises.

Findings (printed by the tests with ``-s``; Design weights Q = diag(1e4, 10, 1e4, 10),
r = 0.01, ρ = 8, 5° initial offsets):

* form B holds in every run: ratio 0.17–0.37 without disturbance, 5e-5–2e-3 with one (the
  ratio (2V(T) + ∫‖ê‖²_Q)/(2V(0) + ρ²∫‖d̃‖²) is printed);
* form A holds with ratio ≤ 0.49 for the feedforward law on the nominal model, 0.58 for a
  mismatched plant (only because 2V(0) of the offset still pays for the model error's steady
  error power at T = 5.45 s; the margin shrinks linearly with T), and fails (2.34) for the
  paper's feedback-only law on gait;
* the sampled eq. 67 holds as printed at 95–100 % of the samples; at the others the change of P
  and the dt term account for the excess (the identity holds to ≤ 1e-11 of its scale);
* V rises at 10–49 % of the samples; every rise above rounding level (1e-12 V(0)) is at a
  sample where ρ²‖d̃‖² ≥ ‖ê‖²_Q, without needing the tolerance; the rises are small (≤ 1.2 % of V(0), at the impulse) except with the
  filter, where x̂ starts on the reference and the first updates pull it to the offset plant
  (a rise of 20 % of V(0) at t = 0). With the external d̃ alone the rises are not explained: in
  the runs without disturbance none of them is at a sample where ρ²‖g d‖² ≥ ‖e‖²_Q.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import exohinf
from exohinf import scenarios
from exohinf.experiments import Design

DESIGN = Design()
Q = np.diag(DESIGN.q)
RHO = DESIGN.rho
DT = DESIGN.dt
LEG = exohinf.Exoskeleton(exohinf.ExoParams.default())
_P = exohinf.ExoParams.default().as_dict()
MISMATCH = exohinf.ExoParams(**{**_P, "m1": _P["m1"] * 0.9, "m2": _P["m2"] * 1.2, "d1": _P["d1"] * 0.95, "I2": _P["I2"] * 1.1})


@dataclass(frozen=True)
class Run:
    scenario: str
    mode: str = "feedforward"
    disturbance: exohinf.Disturbance | None = None
    estimate: bool = False
    plant: exohinf.ExoParams | None = None


RUNS = {
    "setpoint1_offset": Run("setpoint1"),
    "setpoint2_step": Run("setpoint2", disturbance=exohinf.Disturbance.step([5.0, -3.0], 1.0, t_end=4.0)),
    "setpoint6_sinusoid": Run("setpoint6", disturbance=exohinf.Disturbance.sinusoid([6.0, 3.0], 0.7, phase=0.5)),
    "gait_offset": Run("gait_free"),
    "gait_sinusoid": Run("gait_free", disturbance=exohinf.Disturbance.sinusoid([4.0, 2.0], 2.0)),
    "gait_impulse": Run("gait_free", disturbance=exohinf.Disturbance.impulse([2.0, -1.0], 1.5, width=0.01)),
    "gait_noise": Run("gait_free", disturbance=exohinf.Disturbance.noise([3.0, 1.5], 10.0)),
    "gait_filter_noisy_angles": Run("gait_free", disturbance=exohinf.Disturbance.step([3.0, 1.0], 2.0), estimate=True),
    "gait_mismatch": Run("gait_free", plant=MISMATCH),
    "gait_paper_law": Run("gait_free", mode="paper"),
}
#: The run where the external-only form fails (see the module docstring).
EXTERNAL_FORM_FAILS = {"gait_paper_law"}


@dataclass
class Analysis:
    name: str
    n: int
    V: np.ndarray
    eq_true: np.ndarray  # ‖e_k‖²_Q, e = x − x_d
    eq_hat: np.ndarray  # ‖ê_k‖²_Q, ê = x̂ − x_d
    d_ext: np.ndarray  # (N−1, 4) g(x)·d
    d_total: np.ndarray  # (N−1, 4) the total d̃ of the controller's linearization
    sampling: np.ndarray  # (N−1,) tol_k = ê'ΔPê/dt + dt ė'Pė
    P: np.ndarray  # (N, 4, 4) the controller's P_k
    e_hat: np.ndarray  # (N, 4)

    def ratio(self, form: str, with_final_v: bool = True) -> float:
        """(2V(T) + ∫‖e‖²_Q) / (2V(0) + ρ²∫‖d̃‖²) (or without the 2V(T) term)."""
        m = self.n - 1
        e_energy = float(np.sum((self.eq_true if form == "external" else self.eq_hat)[:m]) * DT)
        d = self.d_ext if form == "external" else self.d_total
        rhs = 2.0 * self.V[0] + RHO**2 * float(np.sum(d**2) * DT)
        return (2.0 * self.V[-1] * with_final_v + e_energy) / rhs


_cache: dict[str, Analysis] = {}


def analyse(name: str) -> Analysis:
    if name in _cache:
        return _cache[name]
    spec = RUNS[name]
    sc = scenarios.get(spec.scenario)
    x0 = sc.x0 + np.asarray(DESIGN.x0_offset)
    kwargs: dict = {}
    if spec.estimate:
        kwargs = dict(estimator=DESIGN.filter(LEG), noise_std=DESIGN.noise_std, x_hat0=sc.x0)
    plant = exohinf.Exoskeleton(spec.plant) if spec.plant else LEG
    res = exohinf.simulate(plant, DESIGN.controller(LEG, spec.mode), sc.reference, sc.duration, x0=x0, disturbance=spec.disturbance, seed=7, **kwargs)
    assert res.outcome == "completed"
    n = len(res)
    q, dq, ddq = sc.reference.evaluate(res.t)
    # Replay the controller on the recorded estimates to get P_k, the linearization (A_k, B_k)
    # it used and τ_d,k; the replay must reproduce the recorded torques bit for bit.
    ctrl = DESIGN.controller(LEG, spec.mode)
    ctrl.reset(kwargs.get("x_hat0", x0))
    P = np.empty((n, 4, 4))
    A = np.empty((n, 4, 4))
    B = np.empty((n, 4, 2))
    tau_d = np.zeros((n, 2))
    u = np.zeros((n, 2))
    u_prev = np.zeros(2)
    for k in range(n):
        A[k], B[k] = LEG.jacobians(res.x_hat[k], u_prev)
        u[k] = u_prev = ctrl.update(res.x_hat[k], q[k], dq[k], ddq[k])
        P[k] = ctrl.P
        if spec.mode == "feedforward":
            tau_d[k] = LEG.inverse_dynamics(q[k], dq[k], ddq[k])
    np.testing.assert_array_equal(u, res.u)
    e = res.x - res.x_ref
    e_hat = res.x_hat - res.x_ref
    np.testing.assert_allclose(res.V, 0.5 * np.einsum("ki,kij,kj->k", e_hat, P, e_hat), rtol=1e-12, atol=1e-300)
    e_rate = np.diff(e_hat, axis=0) / DT
    d_total = e_rate - np.einsum("kij,kj->ki", A[:-1], e_hat[:-1]) - np.einsum("kij,kj->ki", B[:-1], (res.u - tau_d)[:-1])
    sampling = np.einsum("ki,kij,kj->k", e_hat[1:], P[1:] - P[:-1], e_hat[1:]) / DT + DT * np.einsum("ki,kij,kj->k", e_rate, P[:-1], e_rate)
    out = Analysis(
        name=name,
        n=n,
        V=res.V,
        eq_true=np.einsum("ki,ij,kj->k", e, Q, e),
        eq_hat=np.einsum("ki,ij,kj->k", e_hat, Q, e_hat),
        d_ext=res.d_tilde[:-1],
        d_total=d_total,
        sampling=sampling,
        P=P,
        e_hat=e_hat,
    )
    _cache[name] = out
    return out


@pytest.mark.parametrize("name", list(RUNS))
def test_hinf_inequality_with_the_total_disturbance(name: str) -> None:
    """Eq. 68 with d̃ = everything the controller's linearization leaves unexplained: holds."""
    a = analyse(name)
    ratio, energy_only = a.ratio("total"), a.ratio("total", with_final_v=False)
    print(f"\n{name}: total d̃: (2V(T) + ∫‖ê‖²_Q)/(2V(0) + ρ²∫‖d̃‖²) = {ratio:.3e} (∫‖ê‖²_Q alone {energy_only:.3e})")
    assert ratio <= 1.0, f"{name}: eq. 68 with the total d̃ fails: ratio {ratio:.4f}"


@pytest.mark.parametrize("name", list(RUNS))
def test_hinf_inequality_with_the_external_disturbance_only(name: str) -> None:
    """Eq. 68 with only the external torques in d̃: holds for the feedforward law on the
    nominal model (a claim, not a theorem: the margin is measured); fails for the paper's pure
    feedback law and for a mismatched plant, where the tracking error is not caused by d."""
    a = analyse(name)
    ratio, energy_only = a.ratio("external"), a.ratio("external", with_final_v=False)
    # The error power after the transient (t ≥ 1 s): how fast the left side keeps growing
    # when no external torque pays for it.
    steady = float(np.mean(a.eq_true[int(1.0 / DT) : a.n - 1]))
    print(
        f"\n{name}: external d̃: (2V(T) + ∫‖e‖²_Q)/(2V(0) + ρ²∫‖g d‖²) = {ratio:.3e} "
        f"(∫‖e‖²_Q alone {energy_only:.3e}); error power ⟨‖e‖²_Q⟩ after 1 s {steady:.3e}"
    )
    if name in EXTERNAL_FORM_FAILS:
        assert ratio > 1.0, f"{name}: expected the external-only form to fail, ratio {ratio:.4f}"
    elif RUNS[name].plant is not None:
        # Holds at T = 5.45 s only because 2V(0) of the offset pays for the model error's
        # steady error power; the margin shrinks linearly with T.
        assert ratio <= 1.0, f"{name}: eq. 68 with the external d̃ only: ratio {ratio:.4f}"
    else:
        assert ratio <= 0.5, f"{name}: eq. 68 with the external d̃ only: ratio {ratio:.4f}"


@pytest.mark.parametrize("name", list(RUNS))
def test_sampled_lyapunov_derivative_bound(name: str) -> None:
    """The sampled eq. 67, ΔV/dt ≤ −½‖ê‖²_Q + ½ρ²‖d̃‖², at every sample up to the two terms the
    proof omits (the change of P, the O(dt) term of the zero-order hold); the identity
    ΔV/dt = bound + ½tol_k − ½‖Pê/ρ − ρd̃‖² itself to 1e-6 of its largest term (this checks the
    replayed P_k, A_k, B_k and τ_d against the record); how often it holds without the terms."""
    a = analyse(name)
    m = a.n - 1
    rate = np.diff(a.V) / DT
    bound = -0.5 * a.eq_hat[:m] + 0.5 * RHO**2 * np.sum(a.d_total**2, axis=1)
    square = 0.5 * np.sum((np.einsum("kij,kj->ki", a.P[:m], a.e_hat[:m]) / RHO - RHO * a.d_total) ** 2, axis=1)
    identity = rate - (bound + 0.5 * a.sampling - square)
    scale = np.max(np.abs(rate)) + np.max(np.abs(bound)) + np.max(np.abs(a.sampling)) + np.max(square)
    strict = float(np.mean(rate <= bound))
    print(
        f"\n{name}: eq. 67 sampled holds at {strict:.4f} of the samples as printed, at all with the ΔP "
        f"and dt terms; identity residual {np.max(np.abs(identity)) / scale:.1e} of its scale"
    )
    assert np.max(np.abs(identity)) <= 1e-6 * scale, f"{name}: the sampled identity is off by {np.max(np.abs(identity)):.3e}"
    assert np.all(rate <= bound + 0.5 * a.sampling + 1e-6 * scale)
    assert strict >= 0.95, f"{name}: eq. 67 as printed holds at only {strict:.4f} of the samples"


@pytest.mark.parametrize("name", list(RUNS))
def test_where_the_lyapunov_function_increases(name: str) -> None:
    """Every rise of V is at a sample where ρ²‖d̃‖² ≥ ‖ê‖²_Q − tol_k (the paper's condition for
    V̇ ≤ 0 fails there); reports how many rises, how large, and how many need the tolerance."""
    a = analyse(name)
    m = a.n - 1
    rise = np.diff(a.V)
    up = rise > 0.0
    # Rises below 1e-12 V(0) are rounding (V falls to 1e-27 V(0) in setpoint1): counted, but the
    # strict condition is asserted on the others only.
    significant = rise > 1e-12 * a.V[0]
    d2 = RHO**2 * np.sum(a.d_total**2, axis=1)
    gap = d2 - a.eq_hat[:m]
    gap_external = RHO**2 * np.sum(a.d_ext**2, axis=1) - a.eq_true[:m]
    slack = 1e-9 * (d2 + a.eq_hat[:m]) + 1e-12 * float(np.max(d2 + a.eq_hat[:m]))
    holds = gap >= -a.sampling - slack
    strict = float(np.mean(gap[significant] >= 0.0)) if significant.any() else 1.0
    external = float(np.mean(gap_external[significant] >= 0.0)) if significant.any() else 1.0
    print(
        f"\n{name}: V rises at {np.mean(up):.3f} of samples ({np.mean(significant):.3f} above 1e-12 V(0)), "
        f"largest rise {np.max(rise):.3e} ({np.max(rise) / a.V[0]:.2e} of V(0), at t = {np.argmax(rise) * DT:.3f} s); "
        f"significant rises where ρ²‖d̃‖² ≥ ‖ê‖²_Q: {strict:.4f} strictly, "
        f"{np.mean(holds[up]) if up.any() else 1.0:.4f} of all rises with the tolerance; with the external d̃ only: {external:.4f}"
    )
    assert np.all(holds[up]), f"{name}: {np.count_nonzero(up & ~holds)} rises of V where ρ²‖d̃‖² < ‖ê‖²_Q − tol"
    # Measured for these runs: no rise needs the tolerance (the ΔP and dt terms are smaller
    # than ρ²‖d̃‖² − ‖ê‖²_Q wherever V rises).
    assert strict == 1.0, f"{name}: {1 - strict:.4f} of the rises need the sampling tolerance"
    if RUNS[name].estimate:
        # The filter's transient: x̂ starts on the reference, the first updates pull it to the
        # offset plant within a few samples; ê (and V) grow while the velocities converge.
        assert np.argmax(rise) * DT < 0.05, f"{name}: largest rise at {np.argmax(rise) * DT:.3f} s"
    else:
        assert np.max(rise) <= 0.05 * a.V[0], f"{name}: largest rise {np.max(rise):.3e}"


def test_the_error_energy_is_bounded_by_the_initial_offset_without_disturbance() -> None:
    """Eq. 69 with M_d = 0 for the nominal feedforward runs without disturbance: the whole
    error energy ∫‖e‖²_Q is less than 2V(0), and V(T) has fallen by many orders of magnitude."""
    for name in ("setpoint1_offset", "gait_offset"):
        a = analyse(name)
        energy = float(np.sum(a.eq_true[: a.n - 1]) * DT)
        print(f"\n{name}: ∫‖e‖²_Q = {energy:.4f}, 2V(0) = {2 * a.V[0]:.4f}, V(T)/V(0) = {a.V[-1] / a.V[0]:.2e}")
        assert energy <= 2.0 * a.V[0]
        assert a.V[-1] <= 1e-4 * a.V[0]
        assert math.isfinite(energy)
