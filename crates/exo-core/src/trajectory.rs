//! Reference trajectories: constant poses, minimum-jerk setpoint sequences, multisines per
//! joint, and C² cubic splines (natural or periodic) whose coefficients are computed into
//! caller-provided slices. Each is generic over the storage of its data — borrowed slices on
//! the real-time path (no allocation), owned vectors in a host such as the Python bindings —
//! and validated once, when built. q̇ and q̈ are analytic; every value is finite for finite t,
//! held constant outside the span (or wrapped when periodic); a NaN t gives the initial pose
//! for steps and natural splines.

use crate::control::{RefPoint, Trajectory};
use crate::params::ParamError;
use crate::types::Vec2;

fn invalid(field: &'static str, value: f64, allowed: &'static str) -> ParamError {
    ParamError { field, value, allowed }
}

fn check_finite(field: &'static str, values: impl IntoIterator<Item = f64>) -> Result<(), ParamError> {
    match values.into_iter().find(|v| !v.is_finite()) {
        Some(bad) => Err(invalid(field, bad, "finite")),
        None => Ok(()),
    }
}

/// A constant pose with zero velocity and acceleration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Constant(pub Vec2);

impl Trajectory for Constant {
    fn at(&self, _t: f64) -> RefPoint {
        RefPoint { q: self.0, ..RefPoint::default() }
    }
}

/// One minimum-jerk move of both joints to `q_target`, from `t_start` over `duration`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MinJerkSegment {
    pub t_start: f64,
    pub duration: f64,
    pub q_target: Vec2,
}

/// Minimum-jerk moves q(τ) = q_from + (q_target − q_from)(10τ³ − 15τ⁴ + 6τ⁵), τ = (t − t_start)
/// / duration, so q̇ = q̈ = 0 at both ends of every move (Flash & Hogan, 1985). Before the first
/// move the pose is `q0`, between and after moves the last target is held.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MinJerkSteps<S> {
    q0: Vec2,
    segments: S,
}

impl<S: AsRef<[MinJerkSegment]>> MinJerkSteps<S> {
    /// Checks that every value is finite, durations are > 0 and each move starts no earlier
    /// than the previous one ends.
    pub fn new(q0: Vec2, segments: S) -> Result<Self, ParamError> {
        check_finite("q0", q0.iter().copied())?;
        let mut previous_end = f64::NEG_INFINITY;
        for s in segments.as_ref() {
            check_finite("segment", [s.t_start, s.duration, s.q_target[0], s.q_target[1]])?;
            if s.duration <= 0.0 {
                return Err(invalid("segment.duration", s.duration, "> 0"));
            }
            if s.t_start < previous_end {
                return Err(invalid("segment.t_start", s.t_start, ">= the end of the previous segment"));
            }
            previous_end = s.t_start + s.duration;
        }
        Ok(Self { q0, segments })
    }

    /// The moves, in order.
    pub fn segments(&self) -> &[MinJerkSegment] {
        self.segments.as_ref()
    }
}

impl<S: AsRef<[MinJerkSegment]>> Trajectory for MinJerkSteps<S> {
    fn at(&self, t: f64) -> RefPoint {
        let segments = self.segments.as_ref();
        // Index of the last move started at t (none: before the first).
        let started = segments.partition_point(|s| s.t_start <= t);
        let Some(i) = started.checked_sub(1) else {
            return RefPoint { q: self.q0, ..RefPoint::default() };
        };
        let s = &segments[i];
        let tau = (t - s.t_start) / s.duration;
        if tau >= 1.0 {
            return RefPoint { q: s.q_target, ..RefPoint::default() };
        }
        let from = if i == 0 { self.q0 } else { segments[i - 1].q_target };
        let delta = s.q_target - from;
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let shape = t3 * (10.0 - 15.0 * tau + 6.0 * t2);
        let rate = 30.0 * t2 * (1.0 - tau) * (1.0 - tau) / s.duration;
        let accel = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (s.duration * s.duration);
        RefPoint { q: from + delta * shape, dq: delta * rate, ddq: delta * accel }
    }
}

/// One sinusoid a sin(2π f t + φ).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sine {
    pub amplitude: f64,
    pub frequency_hz: f64,
    pub phase: f64,
}

/// q_j(t) = offset_j + Σᵢ aᵢ sin(2π fᵢ t + φᵢ) per joint, defined for every t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Multisine<S> {
    offset: Vec2,
    components: [S; 2],
}

impl<S: AsRef<[Sine]>> Multisine<S> {
    /// Checks that every value is finite and frequencies are ≥ 0.
    pub fn new(offset: Vec2, components: [S; 2]) -> Result<Self, ParamError> {
        check_finite("offset", offset.iter().copied())?;
        for s in components.iter().flat_map(|c| c.as_ref().iter()) {
            check_finite("sine", [s.amplitude, s.frequency_hz, s.phase])?;
            if s.frequency_hz < 0.0 {
                return Err(invalid("sine.frequency_hz", s.frequency_hz, ">= 0"));
            }
        }
        Ok(Self { offset, components })
    }

    /// The sines of the hip and of the knee.
    pub fn components(&self) -> [&[Sine]; 2] {
        [self.components[0].as_ref(), self.components[1].as_ref()]
    }
}

/// Gait-like hip and knee motion at 0.9 Hz (the first two harmonics of a free-speed stride)
/// around q = (0.2, 0.5) rad: the reference of the fixed-rate loop, the benchmarks and the
/// real-time proofs (zero allocation, no panic).
pub fn gait() -> Multisine<&'static [Sine; 2]> {
    Multisine { offset: Vec2::new(0.2, 0.5), components: [&GAIT_HIP, &GAIT_KNEE] }
}

static GAIT_HIP: [Sine; 2] =
    [Sine { amplitude: 0.35, frequency_hz: 0.9, phase: 0.0 }, Sine { amplitude: 0.05, frequency_hz: 1.8, phase: 0.5 }];
static GAIT_KNEE: [Sine; 2] =
    [Sine { amplitude: 0.45, frequency_hz: 0.9, phase: -1.2 }, Sine { amplitude: 0.15, frequency_hz: 1.8, phase: 0.3 }];

impl<S: AsRef<[Sine]>> Trajectory for Multisine<S> {
    fn at(&self, t: f64) -> RefPoint {
        let mut p = RefPoint { q: self.offset, ..RefPoint::default() };
        for (j, sines) in self.components().iter().enumerate() {
            for s in sines.iter() {
                let w = 2.0 * core::f64::consts::PI * s.frequency_hz;
                let (sin, cos) = libm::sincos(w * t + s.phase);
                p.q[j] += s.amplitude * sin;
                p.dq[j] += s.amplitude * w * cos;
                p.ddq[j] -= s.amplitude * w * w * sin;
            }
        }
        p
    }
}

/// End conditions of a cubic spline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SplineEnd {
    /// S'' = 0 at both ends (needs ≥ 2 knots); held constant outside the span.
    Natural,
    /// S, S', S'' continuous across the wrap (needs ≥ 4 knots and y₀ = y_{n−1} to 1e-12 of
    /// max |y|); evaluated modulo the period t_{n−1} − t₀.
    Periodic,
}

/// Tolerance of the periodic closure y₀ = y_{n−1}, relative to max(1, max |y|).
const CLOSURE_TOL: f64 = 1e-12;

fn check_knots(t: &[f64], end: SplineEnd) -> Result<(), ParamError> {
    let needed = match end {
        SplineEnd::Natural => 2,
        SplineEnd::Periodic => 4,
    };
    if t.len() < needed {
        return Err(invalid("t", t.len() as f64, "at least 2 knots (natural) or 4 (periodic)"));
    }
    check_finite("t", t.iter().copied())?;
    match t.windows(2).find(|w| w[1] <= w[0]) {
        Some(w) => Err(invalid("t", w[1], "strictly increasing")),
        None => Ok(()),
    }
}

/// Solves the tridiagonal system aᵢ xᵢ₋₁ + bᵢ xᵢ + cᵢ xᵢ₊₁ = rhsᵢ (i < n = rhs.len()) in place
/// by the Thomas algorithm; `cp` (≥ n) is scratch. Stable without pivoting for the strictly
/// diagonally dominant spline systems (bᵢ = 2(aᵢ + cᵢ), aᵢ, cᵢ > 0).
fn thomas(
    a: impl Fn(usize) -> f64,
    b: impl Fn(usize) -> f64,
    c: impl Fn(usize) -> f64,
    rhs: &mut [f64],
    cp: &mut [f64],
) {
    let n = rhs.len();
    let mut previous = (0.0, 0.0); // (c'ᵢ₋₁, d'ᵢ₋₁)
    for i in 0..n {
        let ai = if i == 0 { 0.0 } else { a(i) };
        let denom = b(i) - ai * previous.0;
        cp[i] = c(i) / denom;
        rhs[i] = (rhs[i] - ai * previous.1) / denom;
        previous = (cp[i], rhs[i]);
    }
    for i in (0..n.saturating_sub(1)).rev() {
        rhs[i] -= cp[i] * rhs[i + 1];
    }
}

/// The knot second derivatives Mᵢ = S''(tᵢ) of the C² cubic spline through (tᵢ, yᵢ), written
/// into `m` (length n), from hᵢ₋₁Mᵢ₋₁ + 2(hᵢ₋₁ + hᵢ)Mᵢ + hᵢMᵢ₊₁ = 6(δᵢ − δᵢ₋₁),
/// hᵢ = tᵢ₊₁ − tᵢ, δᵢ = (yᵢ₊₁ − yᵢ)/hᵢ: a tridiagonal solve for natural ends, a cyclic one
/// (Sherman–Morrison, two tridiagonal solves) for periodic ends; O(n). `scratch` needs 2n.
pub fn spline_second_derivatives(
    t: &[f64],
    y: &[f64],
    end: SplineEnd,
    m: &mut [f64],
    scratch: &mut [f64],
) -> Result<(), ParamError> {
    let n = t.len();
    check_knots(t, end)?;
    if y.len() != n || m.len() != n {
        return Err(invalid("y", y.len() as f64, "one value (and one output slot) per knot"));
    }
    if scratch.len() < 2 * n {
        return Err(invalid("scratch", scratch.len() as f64, ">= 2 * (number of knots)"));
    }
    check_finite("y", y.iter().copied())?;
    let (cp, z) = scratch.split_at_mut(n);
    let h = |i: usize| t[i + 1] - t[i];
    let slope = |i: usize| (y[i + 1] - y[i]) / h(i);
    match end {
        SplineEnd::Natural => {
            // Unknowns M₁ … M_{n−2}; row k is knot k + 1.
            m[0] = 0.0;
            m[n - 1] = 0.0;
            let inner = &mut m[1..n - 1];
            for (k, r) in inner.iter_mut().enumerate() {
                *r = 6.0 * (slope(k + 1) - slope(k));
            }
            thomas(h, |k| 2.0 * (h(k) + h(k + 1)), |k| h(k + 1), inner, cp);
        }
        SplineEnd::Periodic => {
            let scale = y.iter().fold(1.0_f64, |s, v| crate::float::running_max(s, v.abs()));
            if (y[0] - y[n - 1]).abs() > CLOSURE_TOL * scale {
                return Err(invalid("y", y[n - 1] - y[0], "y[last] == y[0] for a periodic spline"));
            }
            // Unknowns M₀ … M_{p−1}, p = n − 1, cyclic: knot −1 is knot p − 1.
            let p = n - 1;
            let prev = |i: usize| if i == 0 { p - 1 } else { i - 1 };
            let a = |i: usize| h(prev(i));
            let b = |i: usize| 2.0 * (h(prev(i)) + h(i));
            let c = h;
            // A = A' + u vᵀ with u = [γ, 0, …, 0, c_{p−1}], v = [1, 0, …, 0, a₀/γ], γ = −b₀.
            let gamma = -b(0);
            let (alpha, beta) = (c(p - 1), a(0));
            let b_mod = |i: usize| {
                if i == 0 {
                    b(0) - gamma
                } else if i == p - 1 {
                    b(p - 1) - alpha * beta / gamma
                } else {
                    b(i)
                }
            };
            let x = &mut m[..p];
            for (i, r) in x.iter_mut().enumerate() {
                *r = 6.0 * (slope(i) - slope(prev(i)));
            }
            thomas(a, b_mod, c, x, cp);
            let z = &mut z[..p];
            z.fill(0.0);
            z[0] = gamma;
            z[p - 1] = alpha;
            thomas(a, b_mod, c, z, cp);
            let factor = (x[0] + beta * x[p - 1] / gamma) / (1.0 + z[0] + beta * z[p - 1] / gamma);
            for (xi, zi) in x.iter_mut().zip(z.iter()) {
                *xi -= factor * zi;
            }
            m[n - 1] = m[0];
        }
    }
    Ok(())
}

/// A C² cubic spline per joint through shared knots t, with knot values y\[j\] and knot second
/// derivatives m\[j\] (from [`spline_second_derivatives`]). On [tᵢ, tᵢ₊₁], with h = tᵢ₊₁ − tᵢ,
/// a = tᵢ₊₁ − t, b = t − tᵢ:
/// S = Mᵢa³/(6h) + Mᵢ₊₁b³/(6h) + (yᵢ/h − Mᵢh/6)a + (yᵢ₊₁/h − Mᵢ₊₁h/6)b.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CubicSpline<S> {
    t: S,
    y: [S; 2],
    m: [S; 2],
    end: SplineEnd,
}

impl<S: AsRef<[f64]>> CubicSpline<S> {
    /// Checks the knots and that every slice has one finite value per knot.
    pub fn new(t: S, y: [S; 2], m: [S; 2], end: SplineEnd) -> Result<Self, ParamError> {
        check_knots(t.as_ref(), end)?;
        for s in y.iter().chain(m.iter()).map(AsRef::as_ref) {
            if s.len() != t.as_ref().len() {
                return Err(invalid("y", s.len() as f64, "one value per knot"));
            }
            check_finite("y", s.iter().copied())?;
        }
        Ok(Self { t, y, m, end })
    }

    /// The knots t.
    pub fn knots(&self) -> &[f64] {
        self.t.as_ref()
    }

    /// The end conditions.
    pub fn end(&self) -> SplineEnd {
        self.end
    }

    /// (S, S', S'') of joint j on interval i at t.
    fn eval(&self, j: usize, i: usize, t: f64) -> (f64, f64, f64) {
        let (y, m) = (self.y[j].as_ref(), self.m[j].as_ref());
        let (t0, t1) = (entry(self.knots(), i), entry(self.knots(), i + 1));
        let (y0, y1, m0, m1) = (entry(y, i), entry(y, i + 1), entry(m, i), entry(m, i + 1));
        let h = t1 - t0;
        let (a, b) = (t1 - t, t - t0);
        let q =
            (m0 * a * a * a + m1 * b * b * b) / (6.0 * h) + (y0 / h - m0 * h / 6.0) * a + (y1 / h - m1 * h / 6.0) * b;
        let dq = (m1 * b * b - m0 * a * a) / (2.0 * h) + (y1 - y0) / h - (m1 - m0) * h / 6.0;
        let ddq = (m0 * a + m1 * b) / h;
        (q, dq, ddq)
    }
}

/// Entry k of a knot slice, NaN when out of range: that cannot happen after
/// [`CubicSpline::new`]'s checks, and a NaN reference would latch the safety layer's
/// non-finite fault where an index panic would stop the loop (tests/no_panic.rs).
fn entry(s: &[f64], k: usize) -> f64 {
    s.get(k).copied().unwrap_or(f64::NAN)
}

impl<S: AsRef<[f64]>> Trajectory for CubicSpline<S> {
    fn at(&self, t: f64) -> RefPoint {
        let knots = self.knots();
        let n = knots.len();
        let last_knot = n.saturating_sub(1);
        let (first, last) = (entry(knots, 0), entry(knots, last_knot));
        let t = match self.end {
            SplineEnd::Periodic => {
                let period = last - first;
                first + crate::float::clamp(t - first - period * libm::floor((t - first) / period), 0.0, period)
            }
            SplineEnd::Natural if t.is_nan() || t < first => return self.hold(0),
            SplineEnd::Natural if t > last => return self.hold(last_knot),
            SplineEnd::Natural => t,
        };
        // The interval [t_i, t_i+1] holding t, i in 0..n − 1 (n ≥ 2 knots).
        let i = knots.partition_point(|&k| k <= t).min(last_knot).max(1) - 1;
        let mut p = RefPoint::default();
        for j in 0..2 {
            (p.q[j], p.dq[j], p.ddq[j]) = self.eval(j, i, t);
        }
        p
    }
}

impl<S: AsRef<[f64]>> CubicSpline<S> {
    /// The knot value `k` held with zero derivatives (natural ends, outside the span).
    fn hold(&self, k: usize) -> RefPoint {
        RefPoint { q: Vec2::new(entry(self.y[0].as_ref(), k), entry(self.y[1].as_ref(), k)), ..RefPoint::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn splines(end: SplineEnd, t: &[f64], y: &[f64], m: &mut [f64]) {
        let mut scratch = [0.0; 64];
        assert_eq!(spline_second_derivatives(t, y, end, m, &mut scratch), Ok(()));
    }

    #[test]
    fn min_jerk_boundary_conditions() {
        let segs = [
            MinJerkSegment { t_start: 0.5, duration: 1.0, q_target: Vec2::new(1.0, -0.5) },
            MinJerkSegment { t_start: 2.0, duration: 0.5, q_target: Vec2::new(0.2, 0.3) },
        ];
        let Ok(traj) = MinJerkSteps::new(Vec2::new(0.1, 0.1), &segs) else { unreachable!() };
        assert_eq!(traj.at(0.0).q, Vec2::new(0.1, 0.1));
        for (t, q) in [
            (0.5, Vec2::new(0.1, 0.1)),
            (1.5, Vec2::new(1.0, -0.5)),
            (2.0, Vec2::new(1.0, -0.5)),
            (2.5, Vec2::new(0.2, 0.3)),
        ] {
            let p = traj.at(t);
            assert!((p.q - q).norm() < 1e-15 && p.dq.norm() < 1e-15 && p.ddq.norm() < 1e-12, "t = {t}");
        }
        // Midpoint: half-way, peak speed 15/8 Δ/T, zero acceleration.
        let mid = traj.at(1.0);
        assert!((mid.q[0] - 0.55).abs() < 1e-15);
        assert!((mid.dq[0] - 1.875 * 0.9).abs() < 1e-14 && mid.ddq[0].abs() < 1e-13);
        // dq and ddq are the derivatives of q (central differences).
        let e = 1e-6;
        let (a, b, c) = (traj.at(0.8 - e), traj.at(0.8), traj.at(0.8 + e));
        assert!(((c.q - a.q) / (2.0 * e) - b.dq).norm() < 1e-8);
        assert!(((c.dq - a.dq) / (2.0 * e) - b.ddq).norm() < 1e-7);
        let overlap = [segs[0], MinJerkSegment { t_start: 1.0, ..segs[1] }];
        assert_eq!(MinJerkSteps::new(Vec2::zeros(), &overlap).map_err(|e| e.field), Err("segment.t_start"));
    }

    #[test]
    fn multisine_sums_components() {
        let hip = [
            Sine { amplitude: 0.2, frequency_hz: 1.0, phase: 0.0 },
            Sine { amplitude: 0.1, frequency_hz: 3.0, phase: 0.5 },
        ];
        let Ok(traj) = Multisine::new(Vec2::new(0.3, 0.4), [&hip[..], &[]]) else { unreachable!() };
        let t = 0.37;
        let w = 2.0 * core::f64::consts::PI;
        let expected = 0.3 + 0.2 * libm::sin(w * t) + 0.1 * libm::sin(3.0 * w * t + 0.5);
        let p = traj.at(t);
        assert!((p.q[0] - expected).abs() < 1e-15 && p.q[1] == 0.4 && p.dq[1] == 0.0);
        let dexp = 0.2 * w * libm::cos(w * t) + 0.3 * w * libm::cos(3.0 * w * t + 0.5);
        assert!((p.dq[0] - dexp).abs() < 1e-14);
    }

    #[test]
    fn natural_spline_interpolates_and_is_c2() {
        let t = [0.0, 0.3, 0.5, 1.1, 1.4, 2.0];
        let y = [0.0, 0.4, -0.2, 0.1, 0.9, 0.5];
        let mut m = [0.0; 6];
        splines(SplineEnd::Natural, &t, &y, &mut m);
        let Ok(s) = CubicSpline::new(&t, [&y, &y], [&m, &m], SplineEnd::Natural) else { unreachable!() };
        for (i, (&ti, &yi)) in t.iter().zip(y.iter()).enumerate() {
            assert!((s.at(ti).q[0] - yi).abs() < 1e-15, "knot {i}");
        }
        let e = 1e-9;
        for &ti in &t[1..5] {
            let (l, r) = (s.at(ti - e), s.at(ti + e));
            assert!((l.dq[0] - r.dq[0]).abs() < 1e-7 && (l.ddq[0] - r.ddq[0]).abs() < 1e-6);
        }
        assert!(s.at(0.0).ddq[0].abs() < 1e-15 && m[5] == 0.0);
        // Held outside the span.
        assert_eq!(s.at(-1.0).q[0], 0.0);
        assert_eq!(s.at(5.0).q[0], 0.5);
        assert_eq!(s.at(5.0).dq[0], 0.0);
        // A cubic with zero end curvature reproduces a straight line exactly.
        let line = [1.0, 1.6, 2.0, 3.2, 3.8, 5.0];
        splines(SplineEnd::Natural, &t, &line, &mut m);
        assert!(m.iter().all(|v| v.abs() < 1e-13));
    }

    #[test]
    fn periodic_spline_wraps_with_continuous_derivatives() {
        let n = 9;
        let mut t = [0.0; 9];
        let mut y = [0.0; 9];
        for i in 0..n {
            t[i] = i as f64 / (n - 1) as f64 * 2.0;
            y[i] = libm::sin(core::f64::consts::PI * t[i]);
        }
        y[n - 1] = y[0];
        let mut m = [0.0; 9];
        splines(SplineEnd::Periodic, &t, &y, &mut m);
        let Ok(s) = CubicSpline::new(&t, [&y, &y], [&m, &m], SplineEnd::Periodic) else { unreachable!() };
        let e = 1e-9;
        let (l, r) = (s.at(2.0 - e), s.at(2.0 + e));
        assert!(
            (l.q[0] - r.q[0]).abs() < 1e-8 && (l.dq[0] - r.dq[0]).abs() < 1e-7 && (l.ddq[0] - r.ddq[0]).abs() < 1e-6
        );
        // One period later (or earlier) the same point.
        let (a, b) = (s.at(0.37), s.at(0.37 + 6.0));
        assert!((a.q[0] - b.q[0]).abs() < 1e-13 && (a.dq[0] - b.dq[0]).abs() < 1e-12);
        assert!((s.at(-1.63).q[0] - a.q[0]).abs() < 1e-13);
        // Close to the sampled sine (8 knots per period).
        assert!((a.q[0] - libm::sin(core::f64::consts::PI * 0.37)).abs() < 5e-3);
        let mut open = y;
        open[n - 1] = 0.1;
        let mut scratch = [0.0; 18];
        let err = spline_second_derivatives(&t, &open, SplineEnd::Periodic, &mut m, &mut scratch);
        assert_eq!(err.map_err(|e| e.field), Err("y"));
    }
}
