"""Validation of the Riccati solver (``exohinf.care``, ``hinf_care``, ``rho_min``) against SciPy,
SLICOT (slycot.sb02md) and published examples.

The NumPy/SciPy reference for the H∞ equation AᵀP + PA + Q − P S P = 0,
S = (2/r) B Bᵀ − ρ⁻² L Lᵀ, poses it as a standard CARE with B̃ = [B, L] and
R̃ = block_diag((r/2) I, −ρ² I), since B̃ R̃⁻¹ B̃ᵀ = S.

Every comparison is made only where the reference itself is trustworthy: it returned, its solution
is stabilizing, its own relative residual is ≤ 1e-10 and (for H∞) it is positive definite. Wherever
we return a solution its relative residual (the report's definition, below) must be ≤ 1e-12. The
solutions must agree to 1e-9 relative (Frobenius) with SciPy on every class, with slycot on the
well-conditioned ones. On the ill-conditioned classes (ρ = 1.001 ρ_min, badly scaled data, an R
of condition number up to 1e10) the double-precision S = (2/r)BBᵀ − ρ⁻²I (or B R⁻¹ Bᵀ) is a
rounding that alone moves P by up to 5e-7 (1e-2 with that R); our refinement evaluates its
residual with the factors of S (exact in double-double, R⁻¹ to double-double), SciPy's extended
pencil never forms S, slycot does (and errs by up to 1e-2). Every disagreement above 1e-9
is settled by a 32-digit solution (mpmath Newton iteration) of the data as given: ours must be
within tight regression bounds of it, and a disagreement with SciPy is allowed only where that
solution shows SciPy to be the one in error.
BLAS is pinned to one thread (a multi-threaded OpenBLAS makes a 4×4 SciPy solve 10× slower on a
small shared box). Run with ``-s`` to see the per-class summary.
"""

from __future__ import annotations

import ctypes
import math
import warnings

import numpy as np
import pytest
import scipy.linalg as sl

import exohinf

slycot = pytest.importorskip("slycot")
mp = pytest.importorskip("mpmath")


def _single_thread_blas():
    """Pin every loaded OpenBLAS to one thread (the env variables are read only at load)."""
    with open("/proc/self/maps") as maps:
        paths = {ln.split()[-1] for ln in maps if "openblas" in ln.lower() and ln.split()[-1].startswith("/")}
    for path in sorted(paths):
        lib = ctypes.CDLL(path)
        for name in ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads", "openblas_set_num_threads"):
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(ctypes.c_int(1))
                break


_single_thread_blas()

AGREE = 1e-9
OUR_RESIDUAL = 1e-12
REF_RESIDUAL = 1e-10


# --- references -------------------------------------------------------------------------------


def hinf_weight(B, r, rho, L=None):
    L = np.eye(B.shape[0]) if L is None else L
    return (2.0 / r) * B @ B.T - (1.0 / rho**2) * L @ L.T


def relative_residual(A, S, Q, P):
    """The report's definition: ‖R‖_F / ‖ |Q| + |Aᵀ||P| + |P||A| + |P||S||P| ‖_F."""
    R = A.T @ P + P @ A + Q - P @ S @ P
    aA, aP, aS, aQ = map(np.abs, (A, P, S, Q))
    return np.linalg.norm(R) / max(np.linalg.norm(aQ + aA.T @ aP + aP @ aA + aP @ aS @ aP), 1e-300)


def scipy_hinf(A, B, Q, r, rho, L=None):
    n = A.shape[0]
    L = np.eye(n) if L is None else L
    Bt = np.hstack([B, L])
    Rt = sl.block_diag((r / 2.0) * np.eye(B.shape[1]), -(rho**2) * np.eye(L.shape[1]))
    return sl.solve_continuous_are(A, Bt, Q, Rt)


def slycot_care(A, S, Q):
    X, *_ = slycot.sb02md(A.shape[0], A.copy(), S.copy(), Q.copy(), "C")
    return X


def trustworthy(A, S, Q, P, need_pd):
    """The reference returned a stabilizing solution with a small residual (and PD if asked)."""
    if P is None or not np.all(np.isfinite(P)):
        return False
    P = 0.5 * (P + P.T)
    if np.linalg.eigvals(A - S @ P).real.max() >= 0:
        return False
    if relative_residual(A, S, Q, P) > REF_RESIDUAL:
        return False
    if need_pd and np.linalg.eigvalsh(P).min() <= 1e-13 * np.abs(np.linalg.eigvalsh(P)).max():
        return False
    return True


def call(f, *args):
    """f(*args), or None when it raises (LinAlgError, ValueError, slycot errors)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return f(*args)
    except Exception:  # noqa: BLE001 - any reference failure means "no reference"
        return None


def rel(P, Pr):
    return np.linalg.norm(P - Pr) / np.linalg.norm(Pr)


def exact_weight(B, R=None, r=None, rho=None):
    """S of the data as given, in 32-digit arithmetic: B R⁻¹ Bᵀ (LQR) or (2/r) B Bᵀ − ρ⁻² I (H∞).
    The double-precision S slycot forms (and our Schur step) is rounded, and on the
    ill-conditioned classes that rounding alone moves P by up to ~5e-7."""
    mp.mp.dps = 32
    Bm = mp.matrix(B.tolist())
    if R is not None:
        return Bm * mp.inverse(mp.matrix(R.tolist())) * Bm.T
    return (mp.mpf(2) / mp.mpf(r)) * Bm * Bm.T - mp.eye(B.shape[0]) / mp.mpf(rho) ** 2


def exact_solution(A, Sm, Q, P0, dps=32, steps=8):
    """The solution near P0 to `dps` digits of AᵀP + PA + Q − P Sm P = 0, Sm an mpmath matrix
    (`exact_weight`): Newton's method in mpmath (Kronecker Lyapunov solves)."""
    mp.mp.dps = dps
    n = A.shape[0]
    Am, Qm = (mp.matrix(M.tolist()) for M in (A, Q))
    P = mp.matrix((0.5 * (P0 + P0.T)).tolist())
    for _ in range(steps):
        R = Am.T * P + P * Am + Qm - P * Sm * P
        if mp.mnorm(R, "f") < mp.mpf(10) ** (8 - dps) * (1 + mp.mnorm(P, "f")) ** 2:
            break
        Ac = Am - Sm * P
        K = mp.zeros(n * n, n * n)
        rhs = mp.zeros(n * n, 1)
        for i in range(n):
            for j in range(n):
                row = i + j * n
                rhs[row] = -R[i, j]
                for k in range(n):
                    K[row, k + j * n] += Ac[k, i]
                    K[row, i + k * n] += Ac[k, j]
        d = mp.lu_solve(K, rhs)
        for i in range(n):
            for j in range(n):
                P[i, j] += d[i + j * n]
    return np.array([[float(P[i, j]) for j in range(n)] for i in range(n)])


WELL_CONDITIONED = ("lqr", "hinf", "exoskeleton")
ILL_CONDITIONED = (
    "hinf_near_rho_min",
    "badly_conditioned_lqr",
    "badly_conditioned_hinf",
    "badly_conditioned_lqr_full_r",
    "lqr_ill_conditioned_r",
)


# --- problem classes --------------------------------------------------------------------------

EXO = exohinf.Exoskeleton(exohinf.ExoParams.default())


def random_system(rng, n=4, m=2, scale=10.0):
    A = rng.normal(scale=scale, size=(n, n))
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(n, n))
    Q = C.T @ C + 1e-2 * np.eye(n)
    return A, B, Q


def badly_scaled_system(rng):
    """A random system under a diagonal similarity of spread 10^±2 (strongly non-normal, badly
    scaled A and B), Q with entries from 1e-3 to 1e5."""
    A0, B0, _ = random_system(rng, scale=3.0)
    d = 10 ** rng.uniform(-2, 2, size=4)
    Q = np.diag(10 ** rng.uniform(-3, 5, size=4))
    return np.diag(d) @ A0 @ np.diag(1 / d), np.diag(d) @ B0, Q


def exo_system(rng):
    x = np.array([rng.uniform(-1, 1), rng.uniform(-3, 3), rng.uniform(0, 1.5), rng.uniform(-3, 3)])
    u = rng.uniform(-20, 20, size=2)
    A, B = EXO.jacobians(x, u)
    q_pos = 10 ** rng.uniform(0, 5)
    q_vel = 10 ** rng.uniform(0, 2)
    return A, B, np.diag([q_pos, q_vel, q_pos, q_vel])


def build_problems():
    """(class, kind, A, B, Q, r, rho or R) tuples; kind is 'lqr' (care) or 'hinf'."""
    rng = np.random.default_rng(20240601)
    problems = []
    # LQR via care (R = (r/2) I), well conditioned.
    for i in range(500):
        A, B, Q = random_system(rng, scale=[1.0, 10.0, 50.0][i % 3])
        r = 10 ** rng.uniform(-3, -2)
        problems.append(("lqr", "lqr", A, B, Q, (r / 2) * np.eye(2)))
    # Indefinite H∞ at 1.5–5 ρ_min, random systems.
    for i in range(550):
        A, B, Q = random_system(rng, scale=[1.0, 10.0][i % 2])
        r = 10 ** rng.uniform(-3, -2)
        rho = exohinf.rho_min(A, B, Q, r, rtol=1e-9) * rng.uniform(1.5, 5.0)
        problems.append(("hinf", "hinf", A, B, Q, r, rho))
    # Near ρ_min: ρ = 1.001 ρ_min.
    for i in range(350):
        A, B, Q = random_system(rng, scale=[1.0, 10.0][i % 2])
        r = 10 ** rng.uniform(-3, -2)
        rho = exohinf.rho_min(A, B, Q, r, rtol=1e-9) * 1.001
        problems.append(("hinf_near_rho_min", "hinf", A, B, Q, r, rho))
    # Exoskeleton Jacobians, the brief's weight ranges, ρ in [1.2, 20] where feasible.
    while sum(1 for p in problems if p[0] == "exoskeleton") < 350:
        A, B, Q = exo_system(rng)
        r = 10 ** rng.uniform(-3, -2)
        rho = rng.uniform(1.2, 20.0)
        problems.append(("exoskeleton", "hinf", A, B, Q, r, rho))
    # Badly conditioned (`badly_scaled_system`): LQR and H∞ at 2 ρ_min.
    for i in range(300):
        A, B, Q = badly_scaled_system(rng)
        r = 10 ** rng.uniform(-3, -2)
        if i % 2 == 0:
            problems.append(("badly_conditioned_lqr", "lqr", A, B, Q, (r / 2) * np.eye(2)))
        else:
            rho = 2.0 * exohinf.rho_min(A, B, Q, r, rtol=1e-9)
            problems.append(("badly_conditioned_hinf", "hinf", A, B, Q, r, rho))
    # The same badly scaled LQR with a full, positive definite R (condition number ≤ 1.5).
    for _ in range(100):
        A, B, Q = badly_scaled_system(rng)
        M = rng.normal(size=(2, 2))
        R = (10 ** rng.uniform(-3, -2) / 2) * (np.eye(2) + 0.5 * (M @ M.T) / np.linalg.norm(M) ** 2)
        problems.append(("badly_conditioned_lqr_full_r", "lqr", A, B, Q, R))
    # LQR with a full R of condition number 1e4 … 1e10 (a rotated diagonal): R⁻¹ rounded to
    # double is κ(R)ε off, and so is a weight B R⁻¹ Bᵀ made of it.
    for i in range(100):
        A, B, Q = random_system(rng, scale=[1.0, 10.0][i % 2])
        U, _ = np.linalg.qr(rng.normal(size=(2, 2)))
        R = (10 ** rng.uniform(-3, -2) / 2) * (U @ np.diag([1.0, 10 ** -rng.uniform(4, 10)]) @ U.T)
        problems.append(("lqr_ill_conditioned_r", "lqr", A, B, Q, 0.5 * (R + R.T)))
    return problems


@pytest.fixture(scope="module")
def problems():
    return build_problems()


@pytest.fixture(scope="module")
def results(problems):
    """Solve every problem with exohinf, SciPy and slycot; collect per-class statistics."""
    stats = {}
    for prob in problems:
        cls, kind, A, B, Q = prob[:5]
        if kind == "lqr":
            R = prob[5]
            # S rounded from its 32-digit value (np.linalg.solve would be κ(R)ε off).
            S = np.array(exact_weight(B, R=R).tolist(), dtype=float)
            ours = call(exohinf.care, A, B, Q, R)
            ref = call(sl.solve_continuous_are, A, B, Q, R)
            need_pd = False
        else:
            r, rho = prob[5], prob[6]
            S = hinf_weight(B, r, rho)
            ours = call(exohinf.hinf_care, A, B, Q, r, rho)
            ref = call(scipy_hinf, A, B, Q, r, rho)
            need_pd = True
        sly = call(slycot_care, A, S, Q)
        st = stats.setdefault(
            cls,
            dict(problems=0, ours_ok=0, scipy_good=0, slycot_good=0, ours_fail_where_scipy_good=0,
                 ours_fail_where_slycot_good=0, max_rel_scipy=0.0, max_rel_slycot=0.0,
                 max_residual=0.0, over_agree_scipy=0, over_agree_slycot=0, examples=[],
                 refereed=0, max_err_ours=0.0, max_err_scipy=0.0, max_err_slycot=0.0, worse_than_scipy=[],
                 scipy_in_error=0),
        )
        st["problems"] += 1
        if ours is not None:
            st["ours_ok"] += 1
            st["max_residual"] = max(st["max_residual"], relative_residual(A, S, Q, ours))
        disagree = False
        good = {}
        for name, P in (("scipy", ref), ("slycot", sly)):
            if trustworthy(A, S, Q, P, need_pd):
                good[name] = P
                st[f"{name}_good"] += 1
                if ours is None:
                    st[f"ours_fail_where_{name}_good"] += 1
                    st["examples"].append((name, prob))
                else:
                    e = rel(ours, P)
                    st[f"max_rel_{name}"] = max(st[f"max_rel_{name}"], e)
                    if e > AGREE:
                        disagree = True
                        st[f"over_agree_{name}"] += 1
                        st["examples"].append((name, prob))
        if disagree:
            # Settle it with the 32-digit solution (Newton from the reference: it converges to
            # the stabilizing solution when started this close).
            # The referee is the solution of the data as given (S formed in 32 digits), not
            # of a double-precision S: which rounding of S the referee inherits would otherwise
            # decide the verdict (it differs with the machine's BLAS kernels).
            weights = dict(R=prob[5]) if kind == "lqr" else dict(r=prob[5], rho=prob[6])
            X = exact_solution(A, exact_weight(B, **weights), Q, good.get("scipy", ours))
            st["refereed"] += 1
            e_ours = rel(ours, X)
            st["max_err_ours"] = max(st["max_err_ours"], e_ours)
            for name, P in good.items():
                st[f"max_err_{name}"] = max(st[f"max_err_{name}"], rel(P, X))
            if "scipy" in good:
                e_scipy = rel(good["scipy"], X)
                if e_ours > max(AGREE, 10 * e_scipy):
                    st["worse_than_scipy"].append((e_ours, e_scipy))
                if rel(ours, good["scipy"]) > AGREE and e_scipy > 100 * e_ours:
                    st["scipy_in_error"] += 1
    print("\nRiccati validation summary (relative Frobenius errors):")
    for cls, st in stats.items():
        print(
            f"  {cls:24s} n={st['problems']:4d} ours_ok={st['ours_ok']:4d} scipy_good={st['scipy_good']:4d} "
            f"slycot_good={st['slycot_good']:4d} max_rel_scipy={st['max_rel_scipy']:.1e} "
            f"max_rel_slycot={st['max_rel_slycot']:.1e} max_residual={st['max_residual']:.1e} "
            f"fail_vs_scipy={st['ours_fail_where_scipy_good']} fail_vs_slycot={st['ours_fail_where_slycot_good']} "
            f">1e-9: {st['over_agree_scipy']}/{st['over_agree_slycot']}"
        )
        if st["refereed"]:
            print(
                f"  {'':24s} vs 32-digit solution on the {st['refereed']} disagreements: ours {st['max_err_ours']:.1e}, "
                f"scipy {st['max_err_scipy']:.1e}, slycot {st['max_err_slycot']:.1e}; "
                f"worse than 10x scipy: {len(st['worse_than_scipy'])}, "
                f"over 1e-9 from scipy where scipy errs: {st['scipy_in_error']}"
            )
    return stats


def test_at_least_2000_problems(results):
    assert sum(st["problems"] for st in results.values()) >= 2000
    # Every class has a trustworthy SciPy reference for most of its problems.
    for cls, st in results.items():
        assert st["scipy_good"] >= 0.5 * st["problems"], cls


def test_our_residual_is_at_the_rounding_level(results):
    for cls, st in results.items():
        assert st["max_residual"] <= OUR_RESIDUAL, (cls, st["max_residual"])


def test_we_solve_whatever_scipy_and_slycot_solve(results):
    for cls, st in results.items():
        assert st["ours_fail_where_scipy_good"] == 0, (cls, st["examples"][:2])
        assert st["ours_fail_where_slycot_good"] == 0, (cls, st["examples"][:2])


def test_agreement_with_scipy_and_slycot_on_well_conditioned_classes(results):
    for cls in WELL_CONDITIONED:
        st = results[cls]
        assert st["max_rel_scipy"] <= AGREE, (cls, st["max_rel_scipy"])
        assert st["max_rel_slycot"] <= AGREE, (cls, st["max_rel_slycot"])


def test_agreement_with_scipy_on_ill_conditioned_classes(results):
    # 1e-9 with SciPy where it succeeds, save where the 32-digit solution shows SciPy to be
    # more than 100× further from it than we are (none on this problem set: the literal maxima
    # are 6.2e-11 near ρ_min, 7.7e-13 badly scaled LQR, 4.3e-10 badly scaled H∞, 9.9e-11 with an
    # ill-conditioned R — SciPy's own errors; they depend on its BLAS kernels, ours do not).
    for cls in ILL_CONDITIONED:
        st = results[cls]
        assert st["over_agree_scipy"] == st["scipy_in_error"], (cls, st["max_rel_scipy"], st["examples"][:2])


def test_ill_conditioned_classes_against_the_32_digit_solution(results):
    # Where we and a reference disagree by more than 1e-9, we are within 1e-9 of the exact
    # solution of the data or within a factor 10 of SciPy's own error.
    for cls in ILL_CONDITIONED:
        st = results[cls]
        assert not st["worse_than_scipy"], (cls, st["worse_than_scipy"][:3])


def test_ill_conditioned_error_bounds(results):
    # Regression bounds on our worst error against the exact solution of the data on the
    # disagreements. Measured (SciPy's in brackets): near ρ_min 3.2e-13 (6.2e-11), badly scaled
    # LQR 2.8e-13 (7.7e-13), H∞ 1.9e-14 (4.3e-10), LQR with a full R 5.4e-13 (2.5e-12), with an
    # ill-conditioned R 1.3e-13 (1.0e-10). Before the refinement used the factors of S, the
    # rounding of S cost 8.8e-9, 7.6e-8 and 4.6e-7 (and 4.1e-8 on another draw of 150 full-R
    # problems); before R⁻¹ was refined to double-double and the refinement's steps took their
    # operator from the double-double S P, κ(R) = 1e10 cost 2.7e-7.
    for cls in ILL_CONDITIONED:
        assert 0 < results[cls]["refereed"], cls
        assert results[cls]["max_err_ours"] <= 5e-12, (cls, results[cls]["max_err_ours"])


# --- published examples -----------------------------------------------------------------------


# Largest relative difference between the two orderings of the Schur form, per class of the
# H∞ validation problems (measured: 2.8e-15 random H∞, 9.3e-15 exoskeleton, 1.4e-11 at
# 1.001 ρ_min, 1.0e-13 on badly scaled data: the refinement on the factors of S takes both to
# the data's solution; near ρ_min the swaps' refinement stops after one step on two problems,
# 1.4e-11 and 6.3e-12 from it, where the shifts' ends within 2e-14).
ORDERINGS_AGREE = {"hinf": 1e-12, "exoskeleton": 1e-12, "hinf_near_rho_min": 5e-11, "badly_conditioned_hinf": 5e-12}


def test_orderings_by_shifts_and_by_swaps_agree(problems):
    """The default ordering (shifts) and Laub's (swaps) solve the same H∞ problems to the same P,
    and refuse the same ones with the same reason."""
    worst = {}
    for cls, kind, A, B, Q, *weights in problems:
        if kind != "hinf":
            continue
        out = []
        for ordering in ("shifts", "swaps"):
            try:
                out.append(exohinf.hinf_care_report(A, B, Q, *weights, ordering=ordering, spectra=False)[0])
            except exohinf.RiccatiError as e:
                out.append(e.reason)
        shifts, swaps = out
        if isinstance(swaps, str) or isinstance(shifts, str):
            assert shifts == swaps, (cls, shifts, swaps)
            continue
        worst[cls] = max(worst.get(cls, 0.0), rel(shifts, swaps))
    print("\nshifts vs swaps, max relative difference:", {c: f"{v:.1e}" for c, v in worst.items()})
    assert set(worst) == set(ORDERINGS_AGREE)
    for cls, bound in ORDERINGS_AGREE.items():
        assert worst[cls] <= bound, (cls, worst[cls])


def test_an_unknown_ordering_is_a_parameter_error():
    A, B = EXO.jacobians(np.zeros(4), np.zeros(2))
    with pytest.raises(exohinf.ParameterError, match="ordering"):
        exohinf.hinf_care_report(A, B, np.eye(4), 0.01, 8.0, ordering="qz")


def test_slicot_sb02md_documentation_example():
    # A = [[0,1],[0,0]], Q = diag(1,2), G = [[0,0],[0,1]] (B = [0;1], R = 1) → X = [[2,1],[1,2]].
    X = exohinf.care([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.diag([1.0, 2.0]), [[1.0]])
    np.testing.assert_allclose(X, [[2.0, 1.0], [1.0, 2.0]], rtol=0, atol=1e-14)


def test_matlab_care_documentation_example():
    a = np.array([[-3.0, 2.0], [1.0, 1.0]])
    b = np.array([[0.0], [1.0]])
    c = np.array([[1.0, -1.0]])
    X = exohinf.care(a, b, c.T @ c, [[3.0]])
    np.testing.assert_allclose(X, [[0.5895, 1.8216], [1.8216, 8.8188]], atol=5e-5)
    np.testing.assert_allclose(X, sl.solve_continuous_are(a, b, c.T @ c, [[3.0]]), rtol=1e-13)


# --- ρ_min ------------------------------------------------------------------------------------

# At x = 0, u = 0 (default parameters), r = 0.01, L = I: the boundary where the stabilizing P
# turns positive definite (P has an eigenvalue through ∞ there), cross-checked against SciPy below.
RHO_MIN_AT_REST = [
    (np.eye(4), 1.3195276),
    (np.diag([1e4, 10.0, 1e4, 10.0]), 5.5983315),
    (np.diag([1e5, 100.0, 1e5, 100.0]), 12.0725098),
]


@pytest.mark.parametrize("Q, expected", RHO_MIN_AT_REST)
def test_rho_min_of_the_exoskeleton_at_rest(Q, expected):
    A, B = EXO.jacobians(np.zeros(4), np.zeros(2))
    rho, lower, upper = exohinf.rho_min_bracket(A, B, Q, 0.01)
    assert rho == upper and lower < upper <= lower * (1 + 1e-6)
    # The boundary is where U11 turns singular (P → ∞): its last digits depend on rounding.
    assert abs(rho - expected) <= 1e-5 * expected
    assert exohinf.rho_min(A, B, Q, 0.01) == rho
    # Above: success, and SciPy agrees the solution is positive definite and stabilizing.
    P, report = exohinf.hinf_care_report(A, B, Q, 0.01, 1.001 * rho)
    Ps = scipy_hinf(A, B, Q, 0.01, 1.001 * rho)
    assert report.min_eig_p > 0 and np.linalg.eigvalsh(Ps).min() > 0
    assert rel(P, Ps) <= AGREE
    # Below: a typed failure, and SciPy's stabilizing solution is indefinite there.
    with pytest.raises(exohinf.RiccatiError) as err:
        exohinf.hinf_care(A, B, Q, 0.01, 0.999 * rho)
    assert err.value.reason == "NotPositiveDefinite"
    assert "rho_min" in str(err.value)
    assert np.linalg.eigvalsh(scipy_hinf(A, B, Q, 0.01, 0.999 * rho)).min() < 0


def test_no_stabilizing_solution_is_typed_far_below_rho_min():
    A, B = EXO.jacobians(np.zeros(4), np.zeros(2))
    with pytest.raises(exohinf.RiccatiError) as err:
        exohinf.hinf_care(A, B, np.eye(4), 0.01, 1.0)
    assert err.value.reason == "NoStabilizingSolution"
    assert "Re" in str(err.value) and "increase rho" in str(err.value)
    with pytest.raises(np.linalg.LinAlgError):  # SciPy agrees: eigenvalues on the axis
        scipy_hinf(A, B, np.eye(4), 0.01, 1.0)


def test_rho_min_random_bracket_is_consistent_with_scipy():
    rng = np.random.default_rng(7)
    for _ in range(40):
        A, B, Q = random_system(rng)
        r = 0.005
        rho, lower, upper = exohinf.rho_min_bracket(A, B, Q, r, rtol=1e-8)
        Pu = scipy_hinf(A, B, Q, r, 1.0001 * upper)
        assert np.linalg.eigvalsh(Pu).min() > 0
        Pl = call(scipy_hinf, A, B, Q, r, 0.9999 * lower)
        S = hinf_weight(B, r, 0.9999 * lower)
        assert Pl is None or not trustworthy(A, S, Q, Pl, need_pd=True)


# --- the exoskeleton along a gait: warm vs cold -----------------------------------------------


def test_warm_path_along_a_gait_matches_the_cold_path():
    Q = np.diag([100.0, 1.0, 100.0, 1.0])
    r, rho = 0.01, 5.0
    P_prev = None
    paths = {}
    worst = 0.0
    for t in np.arange(0.0, 1.0, 1e-3):
        w = 2 * math.pi
        x = np.array([0.4 * math.sin(w * t), 0.4 * w * math.cos(w * t), 0.6 * (1 - math.cos(w * t)), 0.6 * w * math.sin(w * t)])
        u = EXO.gravity(np.array([x[0], x[2]]))
        A, B = EXO.jacobians(x, u)
        P_cold, rep_cold = exohinf.hinf_care_report(A, B, Q, r, rho)
        if P_prev is not None:
            P_warm, rep_warm = exohinf.hinf_care_report(A, B, Q, r, rho, warm_start=P_prev)
            paths[rep_warm.path] = paths.get(rep_warm.path, 0) + 1
            worst = max(worst, rel(P_warm, P_cold))
            assert rep_warm.residual <= 1e-12
            assert rep_warm.max_real_closed_loop < 0 and rep_warm.min_eig_p > 0
        P_prev = P_cold
    assert worst <= 1e-10, worst
    assert paths.get("Warm", 0) >= 990, paths
    # The certificate-only setting (the controller's) gives the same P.
    P_c, rep_c = exohinf.hinf_care_report(A, B, Q, r, rho, warm_start=P_prev, spectra=False)
    assert rep_c.path == "Warm" and math.isnan(rep_c.min_eig_p)
    assert rel(P_c, P_cold) <= 1e-10


def test_warm_start_far_off_falls_back_to_schur():
    A, B = EXO.jacobians(np.array([0.3, 0.5, 0.4, -0.5]), np.zeros(2))
    Q = np.diag([100.0, 1.0, 100.0, 1.0])
    P_cold = exohinf.hinf_care(A, B, Q, 0.01, 5.0)
    P, rep = exohinf.hinf_care_report(A, B, Q, 0.01, 5.0, warm_start=-1e3 * np.eye(4))
    assert rep.path.startswith("WarmFallbackToSchur")
    assert rel(P, P_cold) <= 1e-12


# --- larger orders ----------------------------------------------------------------------------


@pytest.mark.parametrize("n", [8, 12, 16])
def test_care_larger_orders_against_scipy(n):
    rng = np.random.default_rng(n)
    worst, worst_res, compared = 0.0, 0.0, 0
    # Well-controllable systems (n/4 or n/2 inputs): with a single input and A of scale 5 the
    # solutions reach ‖P‖ ~ 1e6 … 1e11 and SciPy and we both drift to 1e-9 … 1e-5 from each
    # other (neither is the more accurate one consistently) — that is the problem's conditioning.
    for i in range(40):
        m = [n // 4, n // 2][i % 2]
        A, B, Q = random_system(rng, n=n, m=m, scale=[1.0, 2.0][i % 2])
        R = np.diag(10 ** rng.uniform(-1, 1, size=m))
        if i % 3 == 2:  # an indefinite R (an H∞-type CARE), feasible or not
            B = np.hstack([B, rng.normal(size=(n, 1))])
            R = sl.block_diag(R, [[-(10.0**2)]])
        S = B @ np.linalg.solve(R, B.T)
        Ps = call(sl.solve_continuous_are, A, B, Q, R)
        if not trustworthy(A, S, Q, Ps, need_pd=False):
            continue
        compared += 1
        P = exohinf.care(A, B, Q, R)  # must succeed where SciPy does
        worst = max(worst, rel(P, Ps))
        worst_res = max(worst_res, relative_residual(A, S, Q, P))
    assert compared >= 30
    assert worst <= AGREE and worst_res <= OUR_RESIDUAL, (worst, worst_res)


# --- ill-conditioned and degenerate problems --------------------------------------------------


def test_nearly_uncontrollable_unstable_mode_is_ill_conditioned_or_solved_accurately():
    # An unstable mode reached through ε: P ~ 1/ε². Either we solve it with a small residual,
    # or we say IllConditioned — never a silent wrong answer.
    for eps in [1e-2, 1e-4, 1e-6, 1e-8, 1e-10]:
        A = np.diag([1.0, -1.0])
        B = np.array([[eps], [1.0]])
        Q = np.eye(2)
        try:
            P = exohinf.care(A, B, Q, [[1.0]])
        except exohinf.RiccatiError as e:
            assert e.reason in ("IllConditioned", "NoStabilizingSolution"), e.reason
            assert eps <= 1e-6
            continue
        S = B @ B.T
        assert relative_residual(A, S, Q, P) <= OUR_RESIDUAL
        assert np.linalg.eigvals(A - S @ P).real.max() < 0


def test_uncontrollable_mode_on_the_axis_is_no_stabilizing_solution():
    A = np.array([[0.0, 1.0], [-1.0, 0.0]])
    with pytest.raises(exohinf.RiccatiError) as err:
        exohinf.care(A, [[0.0], [0.0]], np.eye(2), [[1.0]])
    assert err.value.reason in ("NoStabilizingSolution", "IllConditioned")
    with pytest.raises(exohinf.RiccatiError) as err:
        exohinf.care([[0.0]], [[1.0]], [[1.0]], [[-1.0]])  # P² + 1 = 0: H has ±i
    assert err.value.reason == "NoStabilizingSolution"


def test_extreme_magnitudes_give_the_exactly_scaled_solution():
    # (αA, B, αβQ, R·β/α) has the solution βP for powers of two α, β: data near 1e-298 or
    # 1e270, where the unscaled products underflow or overflow, still give SciPy's P, scaled.
    A, B = EXO.jacobians(np.array([0.2, 1.0, 0.5, -1.0]), np.array([3.0, 1.0]))
    Q, R = np.diag([100.0, 1.0, 100.0, 1.0]), np.diag([0.01, 0.02])
    P_ref = sl.solve_continuous_are(A, B, Q, R)
    for ka, kb in [(-990, 10), (-990, -10), (900, 0), (600, 300), (0, -700)]:
        alpha, beta = 2.0**ka, 2.0**kb
        P = exohinf.care(alpha * A, B, alpha * beta * Q, R * (beta / alpha))
        assert rel(P / beta, P_ref) <= AGREE, (ka, kb)


def test_weights_far_below_a_unit_A_keep_their_solution():
    # A of unit size fixes the scaled frame, so B Bᵀ and Q stay near 1e-170 … 1e-280, whose
    # squares underflow (P = 0 came back, with a residual of 0, while the norms underflowed).
    # PSP is then far below rounding: P is the Lyapunov solution of AᵀP + PA + Q = 0 (SciPy).
    A, _ = EXO.jacobians(np.array([0.2, 1.0, 0.5, -1.0]), np.array([3.0, 1.0]))
    A = A - 5.0 * np.eye(4)  # Hurwitz: the Lyapunov solution is the stabilizing one
    for e in [1e-170, 1e-220, 1e-280]:
        Q = np.diag([100.0, 1.0, 100.0, 1.0]) * e
        P = exohinf.care(A, np.ones((4, 2)) * math.sqrt(e), Q, np.eye(2))
        P_ref = sl.solve_continuous_lyapunov(A.T, -Q / e) * e
        assert rel(P / e, P_ref / e) <= 1e-12, e


def test_unbalanced_weights_are_solved_in_the_balanced_frame():
    # Q ≈ 2^e and B R⁻¹ Bᵀ ≈ 2^−e: the Hamiltonian's norm exceeds its eigenvalues by ≈ 2^e.
    # Beyond 2^±32 ours is solved in the exactly balanced frame — here the e = 0 problem
    # itself, so P = 2^e P₀ to the bit (e = 40 used to be refused as "near the imaginary
    # axis"). SciPy, which balances the pencil but not S against Q, drifts from P₀: 1.5e-13
    # at e = 20, 3.9e-10 at e = 40, 2e-7 at e = 60, and refuses e = 100.
    A, B = EXO.jacobians(np.array([0.2, 1.0, 0.5, -1.0]), np.array([3.0, 1.0]))
    Q = np.diag([100.0, 1.0, 100.0, 1.0])
    P0 = exohinf.care(A, B, Q, np.eye(2))
    assert rel(P0, sl.solve_continuous_are(A, B, Q, np.eye(2))) <= 1e-13
    for e in [40, 60, 100, 200, -60]:
        k = 2.0**e
        P = exohinf.care(A, B, Q * k, np.eye(2) * k)
        assert np.array_equal(P, P0 * k), (e, rel(P / k, P0))
    P = exohinf.care(A, B, Q * 2.0**20, np.eye(2) * 2.0**20)  # left in its own frame
    assert rel(P / 2.0**20, P0) <= 1e-12
    assert rel(P, sl.solve_continuous_are(A, B, Q * 2.0**20, np.eye(2) * 2.0**20)) <= 1e-12


def test_hinf_weight_of_scaled_b_and_r_gives_the_same_solution():
    # (βB, β²r) gives the same S = Σ ((2/r)·b_i)·b_j to the bit for powers of two β, so the same
    # P, also where B Bᵀ overflows (β = 2^510: |βB| ≈ 1e155): formed as (BBᵀ)·(2/r), that
    # weight overflowed, and (B, r) = (1e-200, 1e-300) gave S = 0.
    A, B = EXO.jacobians(np.array([0.2, 1.0, 0.5, -1.0]), np.array([3.0, 1.0]))
    Q, r, rho = np.diag([100.0, 1.0, 100.0, 1.0]), 0.01, 5.0
    P0 = exohinf.hinf_care(A, B, Q, r, rho)
    for k in [200, 500, 510, -200, -480]:
        beta = 2.0**k
        assert np.array_equal(exohinf.hinf_care(A, B * beta, Q, r * beta * beta, rho), P0), k
    # Where B's products reach 2e300 against a weight of 2e-300, the solver's scaled frame took
    # the refinement's factor weights to 0 (it solved S = 0: P = Q/2); the factor is now dropped.
    P = exohinf.hinf_care(-np.eye(2), [[1e-6], [1e300]], np.eye(2) * 1e-300, 1e300, 1e300)
    s22 = 2e-300 * 1e300 * 1e300
    p22 = (-2.0 + math.sqrt(4.0 + 4.0 * s22 * 1e-300)) / (2.0 * s22)
    assert abs(P[1, 1] - p22) <= 1e-13 * p22 and abs(P[0, 0] - 5e-301) <= 1e-13 * 5e-301, P


def test_a_solution_float64_cannot_hold_is_a_typed_error():
    # −2ap + q = 0 (B = 0): p = q/(2|a|).
    assert exohinf.care([[-(2.0**-100)]], [[0.0]], [[2.0**900]], [[1.0]])[0, 0] == 2.0**999
    for a, q in [(-(2.0**-100), 2.0**1000), (-(2.0**200), 2.0**-900)]:
        with pytest.raises(exohinf.RiccatiError, match="outside the range of f64") as err:
            exohinf.care([[a]], [[0.0]], [[q]], [[1.0]])
        assert err.value.reason == "SolutionOutOfRange"


# --- the report -------------------------------------------------------------------------------


def test_report_fields_are_what_they_say():
    A, B = EXO.jacobians(np.array([0.2, 1.0, 0.5, -1.0]), np.array([3.0, 1.0]))
    Q = np.diag([1e4, 10.0, 1e4, 10.0])
    r, rho = 0.005, 8.0
    P, rep = exohinf.hinf_care_report(A, B, Q, r, rho)
    S = hinf_weight(B, r, rho)
    assert rep.path in ("Schur", "SchurRefined")
    # Both evaluations of the residual are at the rounding level (their digits are noise).
    assert rep.residual <= 1e-15 and relative_residual(A, S, Q, P) <= 1e-15
    ev = np.linalg.eigvalsh(P)
    assert rep.min_eig_p == pytest.approx(ev.min(), rel=1e-10)
    assert rep.max_eig_p == pytest.approx(ev.max(), rel=1e-10)
    assert rep.max_real_closed_loop == pytest.approx(np.linalg.eigvals(A - S @ P).real.max(), rel=1e-9)
    assert rep.iterations == rep.qr_sweeps + rep.newton_steps > 0
    assert 0 < rep.rcond <= 1 and 0 < rep.imaginary_axis_distance < 1
    d = rep.as_dict()
    assert d["path"] == rep.path and d["residual"] == rep.residual
    assert "RiccatiReport(" in repr(rep)
    with pytest.raises(AttributeError):
        rep.residual = 0.0  # read-only


def test_balancing_gives_the_same_solution():
    rng = np.random.default_rng(3)
    for _ in range(50):
        A0, B, Q = random_system(rng)
        d = 10 ** rng.uniform(-2, 2, size=4)
        A = np.diag(d) @ A0 @ np.diag(1 / d)
        rho = 2 * exohinf.rho_min(A, B, Q, 0.01)
        P = exohinf.hinf_care(A, B, Q, 0.01, rho)
        Pb, rep = exohinf.hinf_care_report(A, B, Q, 0.01, rho, balance=True)
        assert rel(Pb, P) <= AGREE and rep.residual <= OUR_RESIDUAL


def test_general_L_and_B_shapes():
    rng = np.random.default_rng(5)
    A, B, Q = random_system(rng, n=4, m=3)
    L = rng.normal(size=(4, 2))
    rho = 3 * exohinf.rho_min(A, B, Q, 0.01, L)
    P = exohinf.hinf_care(A, B, Q, 0.01, rho, L)
    np.testing.assert_allclose(P, scipy_hinf(A, B, Q, 0.01, rho, L), rtol=1e-9, atol=1e-9 * np.abs(P).max())
    assert P.dtype == np.float64 and P.shape == (4, 4)
    # n = 6 through hinf_care too.
    A6, B6, Q6 = random_system(rng, n=6, m=2)
    rho6 = 2 * exohinf.rho_min(A6, B6, Q6, 0.01)
    P6 = exohinf.hinf_care(A6, B6, Q6, 0.01, rho6)
    assert rel(P6, scipy_hinf(A6, B6, Q6, 0.01, rho6)) <= AGREE


def test_every_memory_layout_reads_the_same_matrix():
    """C order (read in place), Fortran order, strided views and nested lists give the same bits;
    L = None and an explicit L = I give the same weight and so the same P."""
    rng = np.random.default_rng(11)
    A, B, Q = random_system(rng, n=4, m=2)
    Q[0, 1] += 1e-14  # symmetric to 1e-12 relative: symmetrized the same way in every layout
    rho = 2 * exohinf.rho_min(A, B, Q, 0.01)
    P = exohinf.hinf_care(A, B, Q, 0.01, rho)
    assert P.flags.c_contiguous and P.shape == (4, 4)

    def strided(M):
        big = np.zeros((2 * M.shape[0], 3 * M.shape[1]))
        big[::2, ::3] = M
        return big[::2, ::3]

    for layout in (np.asfortranarray, strided, np.ndarray.tolist):
        Al, Bl, Ql = layout(A), layout(B), layout(Q)
        if layout is not np.ndarray.tolist:
            assert not Al.flags.c_contiguous
        np.testing.assert_array_equal(exohinf.hinf_care(Al, Bl, Ql, 0.01, rho), P)
        np.testing.assert_array_equal(exohinf.hinf_care(A, B, Q, 0.01, rho, warm_start=layout(P)),
                                      exohinf.hinf_care(A, B, Q, 0.01, rho, warm_start=P))
        np.testing.assert_array_equal(exohinf.care(Al, Bl, Ql, layout(np.eye(2))), exohinf.care(A, B, Q, np.eye(2)))
    np.testing.assert_array_equal(exohinf.hinf_care(A, B, Q, 0.01, rho, np.eye(4)), P)
    np.testing.assert_array_equal(exohinf.hinf_care(A, B, Q, 0.01, rho, strided(np.eye(4))), P)
    assert exohinf.rho_min(A, B, Q, 0.01, np.eye(4)) == exohinf.rho_min(A, B, Q, 0.01)
    # The fixed-size readers (here the controller's 4×4 L) as well.
    L = np.eye(4) + 0.1 * np.triu(np.ones((4, 4)), 1)
    for layout in (np.asarray, np.asfortranarray, strided):
        ctrl = exohinf.HinfController(EXO, np.eye(4), 0.01, 5.0, L=layout(L))
        np.testing.assert_array_equal(ctrl.L, L)
    # A non-finite entry is named by its row-major index in every layout.
    Ab = A.copy()
    Ab[1, 2] = np.nan
    for layout in (np.asarray, np.asfortranarray, strided):
        with pytest.raises(exohinf.InputError, match="A: entry 6 is NaN"):
            exohinf.hinf_care(layout(Ab), B, Q, 0.01, rho)
    Qb = Q.copy()
    Qb[2, 0] = 7.0
    with pytest.raises(exohinf.InputError, match=r"Q\[0,2\] = [-0-9.e]+ but Q\[2,0\] = 7$"):
        exohinf.hinf_care(A, B, np.asfortranarray(Qb), 0.01, rho)


# --- argument errors --------------------------------------------------------------------------


def test_bad_arguments_raise_specific_errors():
    A, B = EXO.jacobians(np.zeros(4), np.zeros(2))
    Q = np.eye(4)
    with pytest.raises(exohinf.ParameterError, match="r must be"):
        exohinf.hinf_care(A, B, Q, 0.0, 5.0)
    with pytest.raises(exohinf.ParameterError, match="rho must be"):
        exohinf.hinf_care(A, B, Q, 0.01, -1.0)
    with pytest.raises(exohinf.ParameterError, match="rho must be"):
        exohinf.hinf_care(A, B, Q, 0.01, math.inf)
    # 2/r or 1/rho² out of the double range, and an H∞ weight whose products leave it.
    with pytest.raises(exohinf.ParameterError, match="r is too small: 2/r overflows"):
        exohinf.hinf_care(A, B, Q, 1e-309, 5.0)
    with pytest.raises(exohinf.ParameterError, match="rho is too small"):
        exohinf.hinf_care(A, B, Q, 0.01, 1e-160)
    with pytest.raises(exohinf.InputError, match="overflows"):
        exohinf.hinf_care(A, B * 1e200, Q, 0.01, 5.0)
    with pytest.raises(exohinf.InputError, match="underflows"):
        exohinf.hinf_care(-np.eye(2), [[1e100], [1e-300]], np.eye(2), 1e10, 5.0)
    with pytest.raises(exohinf.InputError, match="B: expected shape"):
        exohinf.hinf_care(A, B[:3], Q, 0.01, 5.0)
    with pytest.raises(exohinf.InputError, match="A: expected shape"):
        exohinf.hinf_care(A[:, :3], B, Q, 0.01, 5.0)
    with pytest.raises(exohinf.InputError, match="finite"):
        exohinf.hinf_care(np.where(A == 1.0, np.nan, A), B, Q, 0.01, 5.0)
    Qa = Q.copy()
    Qa[0, 1] = 0.5
    with pytest.raises(exohinf.InputError, match="Q must be symmetric"):
        exohinf.hinf_care(A, B, Qa, 0.01, 5.0)
    with pytest.raises(exohinf.InputError, match="L: expected shape"):
        exohinf.hinf_care(A, B, Q, 0.01, 5.0, np.eye(3))
    with pytest.raises(exohinf.InputError, match="warm_start"):
        exohinf.hinf_care(A, B, Q, 0.01, 5.0, warm_start=np.eye(3))
    with pytest.raises(exohinf.InputError, match="R is singular"):
        exohinf.care(A, B, Q, np.zeros((2, 2)))
    with pytest.raises(exohinf.InputError, match="R must be symmetric"):
        exohinf.care(A, B, Q, [[1.0, 2.0], [0.0, 1.0]])
    # S = B R⁻¹ Bᵀ = 2e-300, one of its terms lost to underflow in double (it came out halved).
    with pytest.raises(exohinf.InputError, match="underflows"):
        exohinf.care([[-1.0]], [[1e300, 1e-300]], [[1.0]], [[-1.0, 1e300], [1e300, 0.0]])
    with pytest.raises(exohinf.InputError, match="overflows"):
        exohinf.care([[-1.0]], [[1e200]], [[1.0]], [[1.0]])
    with pytest.raises(exohinf.InputError, match="R: expected shape"):
        exohinf.care(A, B, Q, np.eye(3))
    with pytest.raises(exohinf.InputError, match="order"):
        exohinf.care(np.eye(17), np.ones((17, 1)), np.eye(17), [[1.0]])
    with pytest.raises(exohinf.ParameterError, match="rtol"):
        exohinf.rho_min(A, B, Q, 0.01, rtol=2.0)
    # Errors are also the standard Python types.
    assert issubclass(exohinf.InputError, ValueError)
    assert issubclass(exohinf.RiccatiError, np.linalg.LinAlgError)
