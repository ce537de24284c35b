//! The safety layer between a controller and the motors: [`Safe`] wraps any
//! [`JointController`] (the H∞ controller, every baseline) and is itself one, so it composes
//! with the simulator, the lifecycle and the real-time loop. No allocation, no panic.
//!
//! Each sample, in this order:
//!
//! 1. **Non-finite guard.** A NaN or ±∞ in the estimate or the reference (or a non-finite torque
//!    from the wrapped controller) latches [`SafetyFlags::FAULT_NON_FINITE`].
//! 2. **Latched fault → safe torque.** While a fault is latched ([`SafetyFlags::FAULTS`]: the
//!    non-finite guard or the measurement watchdog) the output is the safe torque
//!    ([`SafeTorque`]: zero, or the gravity torque G(q̂) at the last finite estimate before the
//!    fault), saturated, applied at once (the rate limit does not delay a fault response). The
//!    fault stays latched until [`JointController::reset`] or [`Safe::clear_faults`].
//! 3. **Reference clamp.** Each joint's reference angle is clamped into
//!    [q_min + margin, q_max − margin] (its q̇_d and q̈_d are then zeroed), so a reference outside
//!    the range is never tracked ([`SafetyFlags::REFERENCE_CLAMPED`]).
//! 4. **The wrapped controller's torque**, plus
//! 5. **the soft barrier**: inside the margin of a limit a spring-damper torque pushes the joint
//!    back, zero at the edge of the margin and growing linearly past it:
//!    τ_b = k·p + c·v·min(p/margin, 1), with p the penetration into the margin (≥ 0, also
//!    beyond the limit) and v ≥ 0 the velocity towards the limit ([`SafetyFlags::BARRIER`];
//!    [`SafetyFlags::OUT_OF_RANGE`] when the estimate is past the limit itself).
//! 6. **Torque saturation** to ±`torque_limit` per joint ([`SafetyFlags::SATURATED`]).
//! 7. **Torque-rate limit**: |τ(k) − τ(k−1)| ≤ `torque_rate_limit`·dt per joint
//!    ([`SafetyFlags::RATE_LIMITED`]). After a reset τ(k−1) = 0 (a soft start). Since the
//!    saturated target and τ(k−1) are both within the limits, so is the output.
//!
//! The output is therefore always finite and within ±`torque_limit`.
//!
//! **Watchdog.** Whoever receives the measurements (the simulator, the lifecycle `update`) calls
//! [`JointController::measurement`] before each `update`, saying whether this sample's
//! measurement arrived. The estimator predicts through a missing measurement (time update
//! only); after more than `watchdog_samples` consecutive missing samples the layer latches
//! [`SafetyFlags::FAULT_WATCHDOG`] and outputs the safe torque.

use core::fmt;
use core::ops::{BitOr, BitOrAssign};

use crate::control::{Command, ControlStatus, JointController, RefPoint};
use crate::model::{split, Exoskeleton};
use crate::params::ParamError;
use crate::types::{Vec2, Vec4};

/// One degree [rad].
const DEG: f64 = core::f64::consts::PI / 180.0;

/// The torque output while a fault is latched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SafeTorque {
    /// Zero torque on both joints ("safe torque off"): the leg is released to gravity.
    #[default]
    Zero,
    /// The gravity torque G(q̂) at the last finite estimate before the fault: the leg is held
    /// against gravity where it was (not damped; no tracking).
    GravityHold,
}

/// The safety layer's flags: a bit set (`u32`), bitflags-style. Bits 0–7 describe the last
/// sample; bits 8 and up are latched faults.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Hash)]
pub struct SafetyFlags(pub u32);

impl SafetyFlags {
    pub const NONE: Self = Self(0);
    /// The torque was clamped to the torque limit on at least one joint.
    pub const SATURATED: Self = Self(1 << 0);
    /// The torque-rate limit clamped the change on at least one joint.
    pub const RATE_LIMITED: Self = Self(1 << 1);
    /// A joint was inside the barrier margin: the barrier torque was added.
    pub const BARRIER: Self = Self(1 << 2);
    /// A joint's estimated angle was outside [q_min, q_max].
    pub const OUT_OF_RANGE: Self = Self(1 << 3);
    /// The reference was outside the range less the margin and was clamped into it.
    pub const REFERENCE_CLAMPED: Self = Self(1 << 4);
    /// This sample's measurement was missing (the estimate is a prediction).
    pub const MEASUREMENT_MISSING: Self = Self(1 << 5);
    /// The wrapped controller reported a status other than `Ok` (e.g. a held gain).
    pub const CONTROLLER_DEGRADED: Self = Self(1 << 6);
    /// Latched: a non-finite estimate, reference or controller torque was met.
    pub const FAULT_NON_FINITE: Self = Self(1 << 8);
    /// Latched: more than `watchdog_samples` consecutive measurements were missing.
    pub const FAULT_WATCHDOG: Self = Self(1 << 9);
    /// Every latched fault.
    pub const FAULTS: Self = Self(Self::FAULT_NON_FINITE.0 | Self::FAULT_WATCHDOG.0);

    /// Each flag and its name, in bit order (Python's `SAFETY_FLAG_NAMES`).
    pub const NAMES: [(Self, &'static str); 9] = [
        (Self::SATURATED, "saturated"),
        (Self::RATE_LIMITED, "rate_limited"),
        (Self::BARRIER, "barrier"),
        (Self::OUT_OF_RANGE, "out_of_range"),
        (Self::REFERENCE_CLAMPED, "reference_clamped"),
        (Self::MEASUREMENT_MISSING, "measurement_missing"),
        (Self::CONTROLLER_DEGRADED, "controller_degraded"),
        (Self::FAULT_NON_FINITE, "fault_non_finite"),
        (Self::FAULT_WATCHDOG, "fault_watchdog"),
    ];

    pub const fn bits(self) -> u32 {
        self.0
    }

    pub const fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// Whether every bit of `other` is set.
    pub const fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// Whether any bit of `other` is set.
    pub const fn intersects(self, other: Self) -> bool {
        self.0 & other.0 != 0
    }

    /// The latched-fault bits alone.
    pub const fn faults(self) -> Self {
        Self(self.0 & Self::FAULTS.0)
    }
}

impl BitOr for SafetyFlags {
    type Output = Self;
    fn bitor(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

impl BitOrAssign for SafetyFlags {
    fn bitor_assign(&mut self, other: Self) {
        self.0 |= other.0;
    }
}

impl fmt::Display for SafetyFlags {
    /// The names of the set flags joined by `|` ("none" when empty).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return write!(f, "none");
        }
        let mut first = true;
        for (flag, name) in Self::NAMES {
            if self.contains(flag) {
                write!(f, "{}{name}", if first { "" } else { "|" })?;
                first = false;
            }
        }
        Ok(())
    }
}

/// Settings of the safety layer. Every field has a default ([`SafetySettings::default`]);
/// [`SafetySettings::validate`] checks the ranges. Per-joint values are [hip, knee].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetySettings {
    /// Torque limit per joint [N·m], > 0 (∞: none). Default (150, 100).
    pub torque_limit: Vec2,
    /// Torque-rate limit per joint [N·m/s], > 0 (∞: none). Default (10 000, 10 000): 10 N·m
    /// per sample at 1 kHz.
    pub torque_rate_limit: Vec2,
    /// Sample period \[s\] of the rate limit, > 0 (the controller's; the lifecycle and
    /// `exohinf.SafeController` set it). Default 1 ms.
    pub dt: f64,
    /// Lower joint limits \[rad\], not NaN (−∞: none). Default hip −30°, knee 0°.
    pub q_min: Vec2,
    /// Upper joint limits \[rad\], > `q_min` + 2·`barrier_margin` (∞: none). Default hip
    /// +120°, knee +120°.
    pub q_max: Vec2,
    /// Width of the barrier zone inside each limit \[rad\], finite and ≥ 0. Default 5°.
    pub barrier_margin: f64,
    /// Barrier stiffness k per joint [N·m/rad], finite and ≥ 0. Default (300, 200).
    pub barrier_stiffness: Vec2,
    /// Barrier damping c per joint [N·m·s/rad], finite and ≥ 0 (acts only on the velocity
    /// towards the limit). Default (20, 10).
    pub barrier_damping: Vec2,
    /// Clamp the reference into [q_min + margin, q_max − margin]. Default `true`.
    pub clamp_reference: bool,
    /// The torque while a fault is latched. Default [`SafeTorque::Zero`].
    pub safe_torque: SafeTorque,
    /// Consecutive missing measurements bridged by prediction before the watchdog latches its
    /// fault (0: the first missing one). Default 20 (20 ms at 1 kHz).
    pub watchdog_samples: u32,
}

impl Default for SafetySettings {
    fn default() -> Self {
        Self {
            torque_limit: Vec2::new(150.0, 100.0),
            torque_rate_limit: Vec2::new(10_000.0, 10_000.0),
            dt: 1e-3,
            q_min: Vec2::new(-30.0 * DEG, 0.0),
            q_max: Vec2::new(120.0 * DEG, 120.0 * DEG),
            barrier_margin: 5.0 * DEG,
            barrier_stiffness: Vec2::new(300.0, 200.0),
            barrier_damping: Vec2::new(20.0, 10.0),
            clamp_reference: true,
            safe_torque: SafeTorque::Zero,
            watchdog_samples: 20,
        }
    }
}

impl SafetySettings {
    /// No limits at all: infinite torque and rate limits and joint range, no barrier, no
    /// reference clamp, watchdog off (`u32::MAX`). Only the non-finite guard remains (safe
    /// torque zero). The lifecycle's default, so that it behaves as without a safety layer.
    pub fn unlimited() -> Self {
        let inf = Vec2::new(f64::INFINITY, f64::INFINITY);
        Self {
            torque_limit: inf,
            torque_rate_limit: inf,
            q_min: -inf,
            q_max: inf,
            barrier_margin: 0.0,
            barrier_stiffness: Vec2::zeros(),
            barrier_damping: Vec2::zeros(),
            clamp_reference: false,
            watchdog_samples: u32::MAX,
            ..Self::default()
        }
    }

    /// Checks every field's range (the error names the field, the value and the range).
    pub fn validate(&self) -> Result<(), ParamError> {
        let fail = |field, value, allowed| Err(ParamError { field, value, allowed });
        for j in 0..2 {
            if self.torque_limit[j].is_nan() || self.torque_limit[j] <= 0.0 {
                return fail("torque_limit", self.torque_limit[j], "> 0 per joint (inf for no limit)");
            }
            if self.torque_rate_limit[j].is_nan() || self.torque_rate_limit[j] <= 0.0 {
                return fail(
                    "torque_rate_limit",
                    self.torque_rate_limit[j],
                    "> 0 per joint [N m/s] (inf for no limit)",
                );
            }
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return fail("dt", self.dt, "finite and > 0");
        }
        if !(self.barrier_margin.is_finite() && self.barrier_margin >= 0.0) {
            return fail("barrier_margin", self.barrier_margin, "finite and >= 0 [rad]");
        }
        for j in 0..2 {
            if self.q_min[j].is_nan() || self.q_min[j] == f64::INFINITY {
                return fail("q_min", self.q_min[j], "not NaN and < inf [rad] (-inf for no limit)");
            }
            let span = self.q_max[j] - self.q_min[j];
            if span.is_nan() || span <= 2.0 * self.barrier_margin {
                return fail("q_max", self.q_max[j], "> q_min + 2 barrier_margin [rad] (inf for no limit)");
            }
            for (field, v) in
                [("barrier_stiffness", self.barrier_stiffness[j]), ("barrier_damping", self.barrier_damping[j])]
            {
                if !(v.is_finite() && v >= 0.0) {
                    return fail(field, v, "finite and >= 0 per joint");
                }
            }
        }
        Ok(())
    }
}

fn finite<const N: usize>(v: &nalgebra::SVector<f64, N>) -> bool {
    v.iter().all(|e| e.is_finite())
}

/// A controller behind the safety layer (see the module documentation).
#[derive(Clone, Debug)]
pub struct Safe<C> {
    inner: C,
    model: Exoskeleton,
    settings: SafetySettings,
    /// The torque output at the last sample (the rate limit's reference).
    last_torque: Vec2,
    /// The joint angles of the last finite estimate before any fault (gravity hold).
    last_q: Vec2,
    /// Consecutive missing measurements.
    missing: u32,
    /// The latched faults.
    latched: SafetyFlags,
    /// The flags of the last update.
    flags: SafetyFlags,
}

impl<C> Safe<C> {
    /// Wraps `inner`; `model` gives the gravity torque of [`SafeTorque::GravityHold`].
    pub fn new(inner: C, model: Exoskeleton, settings: SafetySettings) -> Result<Self, ParamError> {
        settings.validate()?;
        Ok(Self {
            inner,
            model,
            settings,
            last_torque: Vec2::zeros(),
            last_q: Vec2::zeros(),
            missing: 0,
            latched: SafetyFlags::NONE,
            flags: SafetyFlags::NONE,
        })
    }

    /// The same safety layer (settings, model) around `inner`, in the state after a reset
    /// (no fault latched, soft start from zero torque).
    pub fn wrap<D>(&self, inner: D) -> Safe<D> {
        Safe {
            inner,
            model: self.model,
            settings: self.settings,
            last_torque: Vec2::zeros(),
            last_q: Vec2::zeros(),
            missing: 0,
            latched: SafetyFlags::NONE,
            flags: SafetyFlags::NONE,
        }
    }

    pub fn inner(&self) -> &C {
        &self.inner
    }

    pub fn model(&self) -> &Exoskeleton {
        &self.model
    }

    pub fn inner_mut(&mut self) -> &mut C {
        &mut self.inner
    }

    pub fn settings(&self) -> &SafetySettings {
        &self.settings
    }

    /// The flags of the last update (including the latched faults).
    pub fn flags(&self) -> SafetyFlags {
        self.flags
    }

    /// The latched faults (empty when none).
    pub fn faults(&self) -> SafetyFlags {
        self.latched
    }

    /// Clears the latched faults and the watchdog count: normal control resumes at the next
    /// update (from the present torque, under the rate limit).
    pub fn clear_faults(&mut self) {
        self.latched = SafetyFlags::NONE;
        self.missing = 0;
    }

    /// Latches `fault` (only its bits in [`SafetyFlags::FAULTS`] are kept) from outside.
    pub fn trip(&mut self, fault: SafetyFlags) {
        self.latched |= fault.faults();
    }

    /// The torque output while a fault is latched (before saturation).
    pub fn safe_torque(&self) -> Vec2 {
        match self.settings.safe_torque {
            SafeTorque::Zero => Vec2::zeros(),
            SafeTorque::GravityHold => self.model.gravity(&self.last_q),
        }
    }

    fn saturate(&self, u: Vec2) -> Vec2 {
        crate::control::saturate(u, self.settings.torque_limit)
    }

    fn fault_command(&mut self, flags: SafetyFlags) -> Command {
        let torque = self.saturate(self.safe_torque());
        let torque = if finite(&torque) { torque } else { Vec2::zeros() };
        self.last_torque = torque;
        self.flags = flags | self.latched;
        Command { torque, status: ControlStatus::Faulted, ..Command::default() }
    }

    /// The reference with each joint clamped into the range less the margin.
    fn clamp_reference(&self, reference: &RefPoint, flags: &mut SafetyFlags) -> RefPoint {
        if !self.settings.clamp_reference {
            return *reference;
        }
        let s = &self.settings;
        let mut out = *reference;
        for j in 0..2 {
            let (lo, hi) = (s.q_min[j] + s.barrier_margin, s.q_max[j] - s.barrier_margin);
            if !(lo..=hi).contains(&reference.q[j]) {
                out.q[j] = crate::float::clamp(reference.q[j], lo, hi);
                out.dq[j] = 0.0;
                out.ddq[j] = 0.0;
                *flags |= SafetyFlags::REFERENCE_CLAMPED;
            }
        }
        out
    }

    /// The barrier torque at the estimate (see the module documentation).
    fn barrier(&self, x_hat: &Vec4, flags: &mut SafetyFlags) -> Vec2 {
        let s = &self.settings;
        let (q, dq) = split(x_hat);
        let mut tau = Vec2::zeros();
        for j in 0..2 {
            let (k, c, m) = (s.barrier_stiffness[j], s.barrier_damping[j], s.barrier_margin);
            if q[j] < s.q_min[j] || q[j] > s.q_max[j] {
                *flags |= SafetyFlags::OUT_OF_RANGE;
            }
            let ramp = |p: f64| if m > 0.0 { (p / m).min(1.0) } else { 1.0 };
            let below = s.q_min[j] + m - q[j];
            let above = q[j] - (s.q_max[j] - m);
            if below > 0.0 {
                tau[j] += k * below + c * (-dq[j]).max(0.0) * ramp(below);
                *flags |= SafetyFlags::BARRIER;
            } else if above > 0.0 {
                tau[j] -= k * above + c * dq[j].max(0.0) * ramp(above);
                *flags |= SafetyFlags::BARRIER;
            }
        }
        tau
    }
}

impl<C: JointController> JointController for Safe<C> {
    /// Resets the wrapped controller, clears the latched faults and the watchdog, and starts
    /// the rate limit from zero torque.
    fn reset(&mut self, x0: &Vec4) {
        self.inner.reset(x0);
        let (q, _) = split(x0);
        self.last_q = if finite(&q) { q } else { Vec2::zeros() };
        self.last_torque = Vec2::zeros();
        self.missing = 0;
        self.latched = SafetyFlags::NONE;
        self.flags = SafetyFlags::NONE;
    }

    fn update(&mut self, x_hat: &Vec4, reference: &RefPoint) -> Command {
        let mut flags = if self.missing > 0 { SafetyFlags::MEASUREMENT_MISSING } else { SafetyFlags::NONE };
        if !(finite(x_hat) && finite(&reference.q) && finite(&reference.dq) && finite(&reference.ddq)) {
            self.latched |= SafetyFlags::FAULT_NON_FINITE;
        }
        if !self.latched.is_empty() {
            return self.fault_command(flags);
        }
        self.last_q = split(x_hat).0;
        let reference = self.clamp_reference(reference, &mut flags);
        let command = self.inner.update(x_hat, &reference);
        if command.status != ControlStatus::Ok {
            flags |= SafetyFlags::CONTROLLER_DEGRADED;
        }
        if !finite(&command.torque) {
            self.latched |= SafetyFlags::FAULT_NON_FINITE;
            return self.fault_command(flags);
        }
        let target = command.torque + self.barrier(x_hat, &mut flags);
        let saturated = self.saturate(target);
        if saturated != target {
            flags |= SafetyFlags::SATURATED;
        }
        let step = self.settings.torque_rate_limit * self.settings.dt;
        let delta = saturated - self.last_torque;
        let limited = crate::control::saturate(delta, step);
        if limited != delta {
            flags |= SafetyFlags::RATE_LIMITED;
        }
        let torque = self.last_torque + limited;
        // Finite and within the limits by construction; guarded all the same.
        let torque = if finite(&torque) { self.saturate(torque) } else { Vec2::zeros() };
        self.last_torque = torque;
        self.flags = flags;
        Command { torque, status: command.status, diagnostics: command.diagnostics }
    }

    /// Counts consecutive missing measurements; past `watchdog_samples` latches the watchdog.
    fn measurement(&mut self, arrived: bool) {
        if arrived {
            self.missing = 0;
        } else {
            self.missing = self.missing.saturating_add(1);
            if self.missing > self.settings.watchdog_samples {
                self.latched |= SafetyFlags::FAULT_WATCHDOG;
            }
        }
    }

    fn safety_flags(&self) -> SafetyFlags {
        self.flags
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::{PdGravity, TorqueLimit};
    use crate::testing::model;

    /// A controller that outputs a fixed torque.
    #[derive(Clone, Copy)]
    struct Fixed(Vec2);

    impl JointController for Fixed {
        fn reset(&mut self, _x0: &Vec4) {}
        fn update(&mut self, _x_hat: &Vec4, _reference: &RefPoint) -> Command {
            Command { torque: self.0, ..Command::default() }
        }
    }

    fn safe(torque: Vec2, settings: SafetySettings) -> Safe<Fixed> {
        match Safe::new(Fixed(torque), model(), settings) {
            Ok(s) => s,
            Err(e) => unreachable!("{e}"),
        }
    }

    fn mid() -> (Vec4, RefPoint) {
        let q = Vec2::new(0.5, 0.8);
        (crate::model::join(&q, &Vec2::zeros()), RefPoint { q, ..RefPoint::default() })
    }

    #[test]
    fn default_settings_are_valid_and_each_range_is_checked() {
        assert_eq!(SafetySettings::default().validate(), Ok(()));
        assert_eq!(SafetySettings::unlimited().validate(), Ok(()));
        let d = SafetySettings::default();
        let field = |s: SafetySettings| s.validate().map_err(|e| e.field).err();
        assert_eq!(field(SafetySettings { torque_limit: Vec2::new(0.0, 1.0), ..d }), Some("torque_limit"));
        assert_eq!(field(SafetySettings { torque_limit: Vec2::new(f64::NAN, 1.0), ..d }), Some("torque_limit"));
        assert_eq!(field(SafetySettings { torque_rate_limit: Vec2::new(1.0, -1.0), ..d }), Some("torque_rate_limit"));
        assert_eq!(field(SafetySettings { dt: 0.0, ..d }), Some("dt"));
        assert_eq!(field(SafetySettings { barrier_margin: -0.1, ..d }), Some("barrier_margin"));
        assert_eq!(field(SafetySettings { q_min: Vec2::new(f64::NAN, 0.0), ..d }), Some("q_min"));
        assert_eq!(field(SafetySettings { q_max: Vec2::new(-0.4, 2.0), ..d }), Some("q_max"));
        assert_eq!(field(SafetySettings { barrier_damping: Vec2::new(-1.0, 0.0), ..d }), Some("barrier_damping"));
    }

    #[test]
    fn saturation_and_rate_limit() {
        let (x, r) = mid();
        let mut s = safe(Vec2::new(500.0, -500.0), SafetySettings::default());
        s.reset(&x);
        // 10 N·m per sample from the soft start at zero.
        let c = s.update(&x, &r);
        assert_eq!(c.torque, Vec2::new(10.0, -10.0));
        assert!(s.flags().contains(SafetyFlags::SATURATED | SafetyFlags::RATE_LIMITED));
        for _ in 0..100 {
            s.update(&x, &r);
        }
        assert_eq!(s.update(&x, &r).torque, Vec2::new(150.0, -100.0));
        assert!(!s.flags().contains(SafetyFlags::RATE_LIMITED));
    }

    #[test]
    fn barrier_pushes_back_inside_the_margin_and_beyond_the_limit() {
        let settings =
            SafetySettings { torque_rate_limit: Vec2::new(f64::INFINITY, f64::INFINITY), ..Default::default() };
        let mut s = safe(Vec2::zeros(), settings);
        let r = RefPoint { q: Vec2::new(0.5, 0.8), ..RefPoint::default() };
        // Knee 2° inside the lower margin of 5°, moving towards the limit at 1 rad/s.
        let x = Vec4::new(0.5, 0.0, 3.0 * DEG, -1.0);
        let c = s.update(&x, &r);
        let p = 2.0 * DEG;
        assert!((c.torque[1] - (200.0 * p + 10.0 * (p / (5.0 * DEG)))).abs() < 1e-12);
        assert_eq!(c.torque[0], 0.0);
        assert!(s.flags().contains(SafetyFlags::BARRIER) && !s.flags().contains(SafetyFlags::OUT_OF_RANGE));
        // Hip past its upper limit: pushed down, flagged out of range.
        let x = Vec4::new(125.0 * DEG, 0.0, 0.8, 0.0);
        let c = s.update(&x, &r);
        assert!((c.torque[0] + 300.0 * 10.0 * DEG).abs() < 1e-9);
        assert!(s.flags().contains(SafetyFlags::BARRIER | SafetyFlags::OUT_OF_RANGE));
        // Away from the limits: no barrier.
        s.update(&Vec4::new(0.5, 3.0, 0.8, -3.0), &r);
        assert!(!s.flags().contains(SafetyFlags::BARRIER));
    }

    #[test]
    fn reference_outside_the_range_is_clamped() {
        let m = model();
        let pd = PdGravity { model: m, kp: Vec2::new(100.0, 100.0), kd: Vec2::zeros(), limit: TorqueLimit::default() };
        let settings =
            SafetySettings { torque_rate_limit: Vec2::new(f64::INFINITY, f64::INFINITY), ..Default::default() };
        let Ok(mut s) = Safe::new(pd, m, settings) else { unreachable!() };
        let hi = 115.0 * DEG;
        let x = crate::model::join(&Vec2::new(hi, 0.5), &Vec2::zeros());
        let r = RefPoint { q: Vec2::new(3.0, 0.5), dq: Vec2::new(1.0, 0.0), ..RefPoint::default() };
        let c = s.update(&x, &r);
        // At the clamped reference itself, PD + gravity outputs the gravity torque only.
        assert!((c.torque - m.gravity(&Vec2::new(hi, 0.5))).norm() < 1e-9);
        assert!(s.flags().contains(SafetyFlags::REFERENCE_CLAMPED));
    }

    #[test]
    fn non_finite_input_latches_the_safe_torque_until_reset() {
        let (x, r) = mid();
        for (safe_torque, expected) in
            [(SafeTorque::Zero, Vec2::zeros()), (SafeTorque::GravityHold, model().gravity(&Vec2::new(0.5, 0.8)))]
        {
            let mut s = safe(Vec2::new(5.0, 5.0), SafetySettings { safe_torque, ..Default::default() });
            s.reset(&x);
            s.update(&x, &r);
            let c = s.update(&Vec4::new(f64::NAN, 0.0, 0.0, 0.0), &r);
            assert_eq!((c.torque, c.status), (expected, ControlStatus::Faulted));
            assert!(s.faults().contains(SafetyFlags::FAULT_NON_FINITE));
            // Latched: a finite input again still gets the safe torque.
            assert_eq!(s.update(&x, &r).torque, expected);
            let bad_ref = RefPoint { ddq: Vec2::new(0.0, f64::INFINITY), ..r };
            assert_eq!(s.update(&x, &bad_ref).torque, expected);
            s.clear_faults();
            assert_eq!(s.update(&x, &r).status, ControlStatus::Ok);
            s.trip(SafetyFlags::FAULT_NON_FINITE | SafetyFlags::SATURATED);
            assert_eq!(s.faults(), SafetyFlags::FAULT_NON_FINITE);
            s.reset(&x);
            assert!(s.faults().is_empty());
        }
        // A non-finite torque from the wrapped controller latches the same fault.
        let mut s = safe(Vec2::new(f64::NAN, 0.0), SafetySettings::default());
        let c = s.update(&x, &r);
        assert_eq!((c.torque, c.status), (Vec2::zeros(), ControlStatus::Faulted));
    }

    #[test]
    fn watchdog_bridges_k_missing_samples_then_faults() {
        let (x, r) = mid();
        let mut s = safe(Vec2::new(5.0, 5.0), SafetySettings { watchdog_samples: 3, ..Default::default() });
        s.reset(&x);
        for _ in 0..3 {
            s.measurement(false);
            assert_eq!(s.update(&x, &r).status, ControlStatus::Ok);
            assert!(s.flags().contains(SafetyFlags::MEASUREMENT_MISSING));
        }
        s.measurement(true);
        s.update(&x, &r);
        assert!(s.flags().is_empty());
        for _ in 0..3 {
            s.measurement(false);
            s.update(&x, &r);
        }
        s.measurement(false);
        let c = s.update(&x, &r);
        assert_eq!((c.torque, c.status), (Vec2::zeros(), ControlStatus::Faulted));
        assert!(s.flags().contains(SafetyFlags::FAULT_WATCHDOG | SafetyFlags::MEASUREMENT_MISSING));
        // Measurements back: still latched until cleared.
        s.measurement(true);
        assert_eq!(s.update(&x, &r).status, ControlStatus::Faulted);
        s.clear_faults();
        assert_eq!(s.update(&x, &r).status, ControlStatus::Ok);
    }

    #[cfg(feature = "std")]
    #[test]
    fn flags_print_their_names() {
        use std::string::ToString;
        assert_eq!(SafetyFlags::NONE.to_string(), "none");
        assert_eq!((SafetyFlags::SATURATED | SafetyFlags::FAULT_WATCHDOG).to_string(), "saturated|fault_watchdog");
    }
}
