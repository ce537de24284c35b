"""Nonlinear MPC of the exoskeleton with CasADi, the slow baseline of ``exohinf compare``.

The optimal control problem, solved every ``step`` seconds over ``horizon`` intervals of
``step`` (multiple shooting: the states at the nodes are variables, continuity constraints
x_{k+1} = F(x_k, u_k) with F one or more classical RK4 steps of the corrected model written in
CasADi symbols, :func:`casadi_dynamics`):

    min Σ_k step·[ e_kᵀ Q e_k + (r/2)‖u_k − τ_d,k‖² ] + e_Nᵀ P e_N,   e_k = x_k − x_d(t + k·step),

with τ_d the flatness torque of the reference at the nodes, |u_j| ≤ the torque limits when
given, x_0 the state estimate. The weights are those of the H∞/LQR design (the LQR cost
∫ eᵀQe + (r/2)‖v‖² dt is the one whose Riccati equation has S = (2/r)BBᵀ), and the terminal
weight P is the LQR solution at the rest posture with the same Q and r (a standard stabilizing
choice), so the NMPC optimizes over the nonlinear model, with the reference preview and the
constraints, what the others approximate.

It is solved by CasADi's ``sqpmethod`` with the ``qrqp`` QP solver (default: about three
times faster here for the same solutions) or by IPOPT (then warm-started with the multipliers
too), both from the previous plan shifted by one interval. By default it re-solves once per
interval (100 Hz) and holds the torque in between (zero-order hold, while the plant and the
other controllers run at 1 kHz); ``every`` sets another re-solve period in samples. Every solve is timed with ``time.perf_counter`` around the solver call alone
(:attr:`NmpcController.solve_times`); the simulation itself assumes, as for every controller,
that the torque is available within the sample it was computed for.

CasADi is an optional dependency (``pip install exohinf[compare]``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import numpy.typing as npt

from exohinf._exohinf import (
    ExoParams,
    Exoskeleton,
    LqrController,
    PythonController,
    Reference,
)

__all__ = ["available", "casadi_dynamics", "NmpcController"]


def available() -> bool:
    """Whether CasADi can be imported."""
    try:
        import casadi
    except ImportError:
        return False
    return True


def casadi_dynamics(params: ExoParams) -> Any:
    """ẋ = f(x) + g(x)u of the corrected model as a CasADi ``Function('f', [x, u], [xdot])``
    (SX symbols; the same equations as ``Exoskeleton.dynamics``, see the README)."""
    import casadi as ca

    p = params
    h = p.m2 * p.l1 * p.d2
    m11c = p.I1 + p.I2 + p.m1 * p.d1**2 + p.m2 * p.l1**2 + p.m2 * p.d2**2
    m22 = p.I2 + p.m2 * p.d2**2
    g_hip = p.g * (p.m1 * p.d1 + p.m2 * p.l1)
    g_shank = p.g * p.m2 * p.d2
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    th1, w1, th2, w2 = x[0], x[1], x[2], x[3]
    c2, s2 = ca.cos(th2), ca.sin(th2)
    m11 = m11c + 2 * h * c2
    m12 = -(m22 + h * c2)
    det = m11 * m22 - m12 * m12
    cor1 = -h * s2 * w2 * (2 * w1 - w2)
    cor2 = h * s2 * w1 * w1
    shank = g_shank * ca.sin(th1 - th2)
    gra1 = g_hip * ca.sin(th1) + shank
    gra2 = -shank
    w_1 = u[0] - cor1 - gra1
    w_2 = u[1] - cor2 - gra2
    a1 = (m22 * w_1 - m12 * w_2) / det
    a2 = (-m12 * w_1 + m11 * w_2) / det
    return ca.Function("f", [x, u], [ca.vertcat(w1, a1, w2, a2)], ["x", "u"], ["xdot"])


def _inverse_dynamics(params: ExoParams, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
    """τ = M(q)q̈ + C + G for rows of q, q̇, q̈ (NumPy, vectorized; the model's formulas)."""
    p = params
    h = p.m2 * p.l1 * p.d2
    m11c = p.I1 + p.I2 + p.m1 * p.d1**2 + p.m2 * p.l1**2 + p.m2 * p.d2**2
    m22 = p.I2 + p.m2 * p.d2**2
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    m11 = m11c + 2 * h * c2
    m12 = -(m22 + h * c2)
    shank = p.g * p.m2 * p.d2 * np.sin(q[:, 0] - q[:, 1])
    tau1 = m11 * ddq[:, 0] + m12 * ddq[:, 1] - h * s2 * dq[:, 1] * (2 * dq[:, 0] - dq[:, 1])
    tau1 += p.g * (p.m1 * p.d1 + p.m2 * p.l1) * np.sin(q[:, 0]) + shank
    tau2 = m12 * ddq[:, 0] + m22 * ddq[:, 1] + h * s2 * dq[:, 0] ** 2 - shank
    return np.column_stack([tau1, tau2])


class NmpcController:
    """Nonlinear MPC on the model ``model`` tracking ``reference`` (see the module doc).

    ``Q`` (4×4), ``r``: the weights (default: the design's, diag(1e4, 10, 1e4, 10) and 0.01);
    ``horizon`` intervals of ``step`` [s] (default 15 × 10 ms = 150 ms); ``dt``: the
    simulation's sample period (the NMPC re-solves every round(step/dt) samples);
    ``torque_limit`` [N·m] per joint or None; ``solver`` "sqp" or "ipopt"; ``rk4_steps`` RK4
    steps per interval; ``max_iter`` per solve; ``every``: re-solve every this many samples
    (default step/dt). Use :meth:`controller` as the controller of
    ``exohinf.simulate``.
    """

    def __init__(
        self,
        model: Exoskeleton,
        reference: Reference,
        Q: npt.ArrayLike | None = None,
        r: float = 0.01,
        horizon: int = 15,
        step: float = 0.01,
        dt: float = 1e-3,
        torque_limit: float | npt.ArrayLike | None = None,
        solver: str = "sqp",
        rk4_steps: int = 1,
        max_iter: int = 50,
        every: int | None = None,
    ) -> None:
        import casadi as ca

        if horizon < 1 or step <= 0 or dt <= 0 or rk4_steps < 1:
            raise ValueError("horizon, rk4_steps >= 1 and step, dt > 0 are required")
        self.shift = max(1, int(round(step / dt)))
        if abs(self.shift * dt - step) > 1e-9 * step:
            raise ValueError(f"step ({step}) must be a multiple of dt ({dt})")
        #: Re-solve every `every` samples (default: once per interval, step/dt).
        self.every = self.shift if every is None else int(every)
        if self.every < 1:
            raise ValueError("every must be >= 1")
        self.model = model
        self.params = model.params
        self.reference = reference
        self.Q = np.diag([1e4, 10.0, 1e4, 10.0]) if Q is None else np.asarray(Q, dtype=float)
        self.r = float(r)
        self.horizon, self.step, self.dt = int(horizon), float(step), float(dt)
        self.solver_name = solver
        self.torque_limit = None if torque_limit is None else np.broadcast_to(np.asarray(torque_limit, float), (2,)).copy()
        # Terminal weight: the LQR cost-to-go at rest with the same Q, r.
        self.P = LqrController(model, self.Q, self.r).P

        n, m, N = 4, 2, self.horizon
        f = casadi_dynamics(self.params)
        xs, us = ca.SX.sym("x", n), ca.SX.sym("u", m)
        hstep = self.step / rk4_steps
        xk = xs
        for _ in range(rk4_steps):
            k1 = f(xk, us)
            k2 = f(xk + 0.5 * hstep * k1, us)
            k3 = f(xk + 0.5 * hstep * k2, us)
            k4 = f(xk + hstep * k3, us)
            xk = xk + hstep / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = ca.Function("F", [xs, us], [xk])
        X = ca.SX.sym("X", n, N + 1)
        U = ca.SX.sym("U", m, N)
        x0 = ca.SX.sym("x0", n)
        XR = ca.SX.sym("XR", n, N + 1)
        UR = ca.SX.sym("UR", m, N)
        Qs, Ps = ca.DM(self.Q), ca.DM(self.P)
        cost = ca.SX(0)
        g = [X[:, 0] - x0]
        for k in range(N):
            e = X[:, k] - XR[:, k]
            v = U[:, k] - UR[:, k]
            cost += self.step * (ca.mtimes([e.T, Qs, e]) + 0.5 * self.r * ca.dot(v, v))
            g.append(X[:, k + 1] - F(X[:, k], U[:, k]))
        e = X[:, N] - XR[:, N]
        cost += ca.mtimes([e.T, Ps, e])
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        p = ca.vertcat(x0, ca.vec(XR), ca.vec(UR))
        nlp: dict[str, ca.SX] = {"x": w, "f": cost, "g": ca.vertcat(*g), "p": p}
        opts: dict[str, Any]
        if solver == "ipopt":
            opts = {
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "print_time": False,
                "ipopt.max_iter": max_iter,
                "ipopt.tol": 1e-8,
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": 1e-9,
                "ipopt.warm_start_mult_bound_push": 1e-9,
                "ipopt.mu_init": 1e-4,
            }
            self._solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        elif solver == "sqp":
            opts = {
                "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "print_time": False,
                "max_iter": max_iter,
                "error_on_fail": False,
            }
            self._solver = ca.nlpsol("nmpc", "sqpmethod", nlp, opts)
        else:
            raise ValueError(f"solver must be 'ipopt' or 'sqp', got {solver!r}")
        self._nx = n * (N + 1)
        big = 1e20
        lim = self.torque_limit if self.torque_limit is not None else np.array([big, big])
        self._lbw = np.concatenate([np.full(self._nx, -big), np.tile(-lim, N)])
        self._ubw = np.concatenate([np.full(self._nx, big), np.tile(lim, N)])
        self._ng = n * (N + 1)
        self.solve_times: list[float] = []
        self.iterations: list[int] = []
        self.failures = 0
        self.reset(np.zeros(4))

    # -- the controller interface ------------------------------------------------------------

    def controller(self) -> PythonController:
        """This NMPC as an exohinf controller for ``simulate`` (one callback per sample)."""
        return PythonController(self.update, self.dt, reset=self.reset)

    def reset(self, x0: npt.ArrayLike) -> None:
        """Starts a run: clears the warm start, the held torque and the sample counter (the
        timing lists are kept; :meth:`clear_timing` empties them)."""
        self._k = 0
        self._w: np.ndarray | None = None
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None
        self._u = np.zeros(2)

    def clear_timing(self) -> None:
        self.solve_times.clear()
        self.iterations.clear()
        self.failures = 0

    def _preview(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        times = t + self.step * np.arange(self.horizon + 1)
        q, dq, ddq = self.reference.evaluate(times)
        xr = np.column_stack([q[:, 0], dq[:, 0], q[:, 1], dq[:, 1]])
        ur = _inverse_dynamics(self.params, q[:-1], dq[:-1], ddq[:-1])
        return xr, ur

    def update(self, x_hat: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray, ddq_d: np.ndarray) -> np.ndarray:
        """The torque at this sample: a new solve every ``every`` samples, else the held one."""
        k = self._k
        self._k += 1
        if k % self.every:
            return self._u
        xr, ur = self._preview(k * self.dt)
        N, n = self.horizon, 4
        if self._w is None:
            # Cold start: the reference trajectory and its torques, from the measured state.
            xs = xr.copy()
            xs[0] = x_hat
            w0 = np.concatenate([xs.reshape(-1), ur.reshape(-1)])
            args: dict[str, Any] = {"x0": w0}
        else:
            # Warm start: the previous plan, shifted by one interval when a whole interval has
            # passed since (the usual case), as it was otherwise.
            shifted = self.every == self.shift
            xs = self._w[: self._nx].reshape(N + 1, n)
            us = self._w[self._nx :].reshape(N, 2)
            if shifted:
                xs = np.vstack([xs[1:], xs[-1:]])
                us = np.vstack([us[1:], us[-1:]])
            xs = xs.copy()
            xs[0] = x_hat
            args = {"x0": np.concatenate([xs.reshape(-1), us.reshape(-1)])}
            if self.solver_name == "ipopt" and shifted and self._lam_x is not None and self._lam_g is not None:
                lx = self._lam_x.copy()
                lx[: self._nx] = np.concatenate([lx[n : self._nx], lx[self._nx - n : self._nx]])
                lu = lx[self._nx :].reshape(N, 2)
                lx[self._nx :] = np.vstack([lu[1:], lu[-1:]]).reshape(-1)
                lg = np.concatenate([self._lam_g[n:], self._lam_g[-n:]])
                args.update(lam_x0=lx, lam_g0=lg)
        # CasADi's vec() is column-major: X (4, N+1) flattens node by node, like xs rows.
        p = np.concatenate([np.asarray(x_hat, float), xr.reshape(-1), ur.reshape(-1)])
        start = time.perf_counter()
        sol = self._solver(p=p, lbx=self._lbw, ubx=self._ubw, lbg=np.zeros(self._ng), ubg=np.zeros(self._ng), **args)
        self.solve_times.append(time.perf_counter() - start)
        stats = self._solver.stats()
        self.iterations.append(int(stats.get("iter_count", -1)))
        w = np.asarray(sol["x"]).reshape(-1)
        if not stats.get("success", False):
            self.failures += 1
        if np.all(np.isfinite(w)):
            self._w = w
            self._lam_x = np.asarray(sol["lam_x"]).reshape(-1)
            self._lam_g = np.asarray(sol["lam_g"]).reshape(-1)
            self._u = w[self._nx : self._nx + 2].copy()
        else:  # keep the previous plan's next torque (or τ_d on the first solve)
            self._w = None
            self._u = ur[0].copy() if self.torque_limit is None else np.clip(ur[0], -self.torque_limit, self.torque_limit)
        return self._u

    def timing(self) -> dict[str, float]:
        """Statistics of the solve times so far [ms], the solve count, failures and the median
        solver iterations."""
        t = np.asarray(self.solve_times) * 1e3
        if t.size == 0:
            return {"solves": 0, "failures": self.failures}
        return {
            "solves": int(t.size),
            "failures": int(self.failures),
            "median_ms": float(np.median(t)),
            "p99_ms": float(np.quantile(t, 0.99, method="inverted_cdf")),
            "max_ms": float(t.max()),
            "mean_ms": float(t.mean()),
            "median_iterations": float(np.median(self.iterations)),
            "period_ms": self.every * self.dt * 1e3,
        }
