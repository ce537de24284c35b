//! Physical parameters of the two links (thigh + exoskeleton link, shank + foot + link).

use core::fmt;

/// Parameters of the planar hip/knee chain, SI units.
///
/// Link 1 (thigh): length `l1`, mass `m1` at `d1` from the hip, inertia `I1` about its own
/// centre of mass. Link 2 (shank + foot): length `l2`, mass `m2` at `d2` from the knee,
/// inertia `I2` about its centre of mass. Gravity `g`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[allow(non_snake_case)]
pub struct ExoParams {
    pub m1: f64,
    pub m2: f64,
    pub l1: f64,
    pub l2: f64,
    pub d1: f64,
    pub d2: f64,
    pub I1: f64,
    pub I2: f64,
    pub g: f64,
}

/// A parameter outside its physical range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamError {
    /// Name of the offending field.
    pub field: &'static str,
    /// The value that was rejected.
    pub value: f64,
    /// The allowed range, in words.
    pub allowed: &'static str,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "parameter {} = {} is out of range: allowed {}", self.field, self.value, self.allowed)
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ParamError {}

/// Anthropometric fractions of Winter (2009), *Biomechanics and Motor Control of Human
/// Movement*, 4th ed., table 4.1: segment mass / body mass, centre of mass from the proximal
/// joint / segment length, radius of gyration about the centre of mass / segment length, and
/// segment length / body height.
pub mod winter {
    pub const THIGH_MASS: f64 = 0.100;
    pub const THIGH_COM: f64 = 0.433;
    pub const THIGH_GYRATION: f64 = 0.323;
    pub const THIGH_LENGTH: f64 = 0.245;
    pub const SHANK_FOOT_MASS: f64 = 0.061;
    pub const SHANK_FOOT_COM: f64 = 0.606;
    pub const SHANK_FOOT_GYRATION: f64 = 0.416;
    pub const SHANK_LENGTH: f64 = 0.246;
}

/// Exoskeleton link masses of the default device \[kg\]: aluminium links modelled as uniform
/// rods along the segments, motors at the hip and knee not counted (they sit on the joint axes
/// of the proximal link and add no moment arm about their own joint).
pub const DEFAULT_EXO_THIGH_MASS: f64 = 1.5;
pub const DEFAULT_EXO_SHANK_MASS: f64 = 1.0;
/// Standard gravity [m/s²].
pub const STANDARD_GRAVITY: f64 = 9.81;

impl ExoParams {
    /// Parameters after validation; see [`ExoParams::validate`].
    #[allow(clippy::too_many_arguments, non_snake_case)]
    pub fn new(
        m1: f64,
        m2: f64,
        l1: f64,
        l2: f64,
        d1: f64,
        d2: f64,
        I1: f64,
        I2: f64,
        g: f64,
    ) -> Result<Self, ParamError> {
        let p = Self { m1, m2, l1, l2, d1, d2, I1, I2, g };
        p.validate()?;
        Ok(p)
    }

    /// Checks the physical ranges: all finite; masses, lengths and inertias > 0;
    /// 0 < d1 ≤ l1; d2 > 0; g ≥ 0.
    pub fn validate(&self) -> Result<(), ParamError> {
        let positive = "finite and > 0";
        let checks: [(&'static str, f64, bool, &'static str); 9] = [
            ("m1", self.m1, self.m1 > 0.0, positive),
            ("m2", self.m2, self.m2 > 0.0, positive),
            ("l1", self.l1, self.l1 > 0.0, positive),
            ("l2", self.l2, self.l2 > 0.0, positive),
            ("d1", self.d1, self.d1 > 0.0 && self.d1 <= self.l1, "finite and 0 < d1 <= l1"),
            ("d2", self.d2, self.d2 > 0.0, positive),
            ("I1", self.I1, self.I1 > 0.0, positive),
            ("I2", self.I2, self.I2 > 0.0, positive),
            ("g", self.g, self.g >= 0.0, "finite and >= 0"),
        ];
        for (field, value, ok, allowed) in checks {
            if !value.is_finite() || !ok {
                return Err(ParamError { field, value, allowed });
            }
        }
        Ok(())
    }

    /// A person of `body_mass` \[kg\] and `height` \[m\] wearing the device: Winter's segment
    /// fractions for the limb, plus uniform-rod exoskeleton links of the given masses, combined
    /// by the parallel-axis theorem.
    pub fn from_anthropometrics(
        body_mass: f64,
        height: f64,
        exo_thigh_mass: f64,
        exo_shank_mass: f64,
        g: f64,
    ) -> Result<Self, ParamError> {
        let inputs = [
            ("body_mass", body_mass, body_mass > 0.0, "finite and > 0"),
            ("height", height, height > 0.0, "finite and > 0"),
            ("exo_thigh_mass", exo_thigh_mass, exo_thigh_mass >= 0.0, "finite and >= 0"),
            ("exo_shank_mass", exo_shank_mass, exo_shank_mass >= 0.0, "finite and >= 0"),
        ];
        for (field, value, ok, allowed) in inputs {
            if !value.is_finite() || !ok {
                return Err(ParamError { field, value, allowed });
            }
        }
        let p = Self::anthropometric(body_mass, height, exo_thigh_mass, exo_shank_mass, g);
        p.validate()?;
        Ok(p)
    }

    /// The default wearer: 75 kg, 1.75 m, with the default exoskeleton links
    /// (valid by construction; the unit tests check it).
    pub fn adult_default() -> Self {
        Self::anthropometric(75.0, 1.75, DEFAULT_EXO_THIGH_MASS, DEFAULT_EXO_SHANK_MASS, STANDARD_GRAVITY)
    }

    fn anthropometric(body_mass: f64, height: f64, exo_thigh_mass: f64, exo_shank_mass: f64, g: f64) -> Self {
        let l1 = winter::THIGH_LENGTH * height;
        let l2 = winter::SHANK_LENGTH * height;
        let (m1, d1, i1) = combine_with_rod(
            winter::THIGH_MASS * body_mass,
            winter::THIGH_COM * l1,
            winter::THIGH_GYRATION * l1,
            exo_thigh_mass,
            l1,
        );
        let (m2, d2, i2) = combine_with_rod(
            winter::SHANK_FOOT_MASS * body_mass,
            winter::SHANK_FOOT_COM * l2,
            winter::SHANK_FOOT_GYRATION * l2,
            exo_shank_mass,
            l2,
        );
        Self { m1, m2, l1, l2, d1, d2, I1: i1, I2: i2, g }
    }
}

/// A limb segment (mass `m`, centre of mass at `d`, radius of gyration `k` about it) plus a
/// uniform rod of mass `rod` and length `len` along it: returns the combined mass, centre of
/// mass and inertia about the combined centre of mass.
fn combine_with_rod(m: f64, d: f64, k: f64, rod: f64, len: f64) -> (f64, f64, f64) {
    let rod_d = 0.5 * len;
    let mass = m + rod;
    let com = (m * d + rod * rod_d) / mass;
    let inertia = m * k * k + m * (d - com) * (d - com) + rod * len * len / 12.0 + rod * (rod_d - com) * (rod_d - com);
    (mass, com, inertia)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_matches_the_derivation() {
        let p = ExoParams::adult_default();
        assert!(p.validate().is_ok());
        assert!((p.l1 - 0.42875).abs() < 1e-15);
        assert!((p.l2 - 0.4305).abs() < 1e-15);
        assert!((p.m1 - 9.0).abs() < 1e-12);
        assert!((p.m2 - 5.575).abs() < 1e-12);
        // Centre of mass of thigh (7.5 kg at 0.433 l1) and rod (1.5 kg at l1/2).
        let d1 = (7.5 * 0.433 * p.l1 + 1.5 * 0.5 * p.l1) / 9.0;
        assert!((p.d1 - d1).abs() < 1e-15);
    }

    #[test]
    fn each_field_is_checked() {
        let good = ExoParams::adult_default();
        let mut bad = good;
        bad.d1 = good.l1 * 1.01;
        assert_eq!(bad.validate().map_err(|e| e.field), Err("d1"));
        let mut bad = good;
        bad.I2 = f64::NAN;
        assert_eq!(bad.validate().map_err(|e| e.field), Err("I2"));
        let mut bad = good;
        bad.g = -1.0;
        assert_eq!(bad.validate().map_err(|e| e.field), Err("g"));
        let mut bad = good;
        bad.m1 = 0.0;
        assert_eq!(bad.validate().map_err(|e| e.field), Err("m1"));
    }
}
