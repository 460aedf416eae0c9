//! The robot's 2-D scanning LIDAR, modelled on the Hokuyo UST-10LX that 1/10 research cars
//! carry: 270° field of view in 1081 beams (0.25° apart), 40 scans a second, 10 m range,
//! about ±40 mm accuracy.
//!
//! A scan is one range per beam, beam 0 at −135° (to the right) and the last at +135°, all
//! taken at the pose given (the real sensor sweeps over 25 ms; at 1 m/s that is 2.5 cm, less
//! than its noise). Hits get Gaussian range noise; a beam drops out with a fixed probability
//! and then reads 0.0, as the Hokuyo reports a beam with no return; beyond the range, a beam
//! reads the maximum range.
//!
//! The study needs tens of thousands of scans, so [`scan`] loops over walls, not beams: each
//! wall subtends an interval of bearings from the sensor, and only the beams inside it are
//! intersected with it. A maze of a hundred walls then costs about one intersection per beam
//! per wall it can see, instead of beams × walls.

use std::f64::consts::TAU;

use rand::RngExt;

use super::super::{Rng, gaussian};
use super::{Pose, Segment, Vector2, wrap_angle};

/// The most beams a scan may have: the scan message's capacity.
pub const MAX_BEAMS: usize = 1088;

/// Why a scan or a configuration was refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum LidarError {
    /// Fewer than two beams (no field of view to spread them over) or more than the message
    /// holds.
    #[error("beams must be in 2..={MAX_BEAMS}, got {0}")]
    Beams(usize),
    /// A range, rate or field of view that must be positive is not (or is not finite).
    #[error("{field} must be positive and finite, got {value}")]
    NotPositive {
        /// The [`LidarParams`] field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A field of view beyond a full turn.
    #[error("fov_deg must be at most 360, got {0}")]
    FovTooWide(f64),
    /// Negative or non-finite range noise.
    #[error("noise_m must be non-negative and finite, got {0}")]
    Noise(f64),
    /// A dropout probability outside `[0, 1)`.
    #[error("dropout must be in [0, 1), got {0}")]
    Dropout(f64),
    /// The output buffer does not hold one range per beam.
    #[error("scan buffer holds {got} ranges, the LIDAR has {beams} beams")]
    Length {
        /// The configured beams.
        beams: usize,
        /// The buffer's length.
        got: usize,
    },
    /// The sensor's pose is not finite.
    #[error("LIDAR pose is not finite")]
    Pose,
}

/// The LIDAR's beams, range, rate and imperfections.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LidarParams {
    /// Beams per scan.
    pub beams: usize,
    /// Field of view, degrees, centred on the heading.
    pub fov_deg: f64,
    /// Maximum range, m.
    pub max_range_m: f64,
    /// Scans per second.
    pub rate_hz: f64,
    /// Range noise's standard deviation on a hit, m.
    pub noise_m: f64,
    /// Probability that a beam returns nothing.
    pub dropout: f64,
}

impl Default for LidarParams {
    /// A Hokuyo UST-10LX.
    fn default() -> Self {
        Self {
            beams: 1081,
            fov_deg: 270.0,
            max_range_m: 10.0,
            rate_hz: 40.0,
            // The data sheet's ±40 mm read as two standard deviations.
            noise_m: 0.02,
            // Glancing and dark surfaces: about one beam in a hundred comes back empty.
            dropout: 0.01,
        }
    }
}

impl LidarParams {
    /// Beams within `2..=MAX_BEAMS`, a positive field of view of at most a turn, a positive
    /// range and rate, non-negative noise, a dropout probability below one.
    pub fn validate(&self) -> Result<(), LidarError> {
        if !(2..=MAX_BEAMS).contains(&self.beams) {
            return Err(LidarError::Beams(self.beams));
        }
        let fields = [
            ("fov_deg", self.fov_deg),
            ("max_range_m", self.max_range_m),
            ("rate_hz", self.rate_hz),
        ];
        if let Some(&(field, value)) = fields.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(LidarError::NotPositive { field, value });
        }
        if self.fov_deg > 360.0 {
            return Err(LidarError::FovTooWide(self.fov_deg));
        }
        if !(self.noise_m.is_finite() && self.noise_m >= 0.0) {
            return Err(LidarError::Noise(self.noise_m));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(LidarError::Dropout(self.dropout));
        }
        Ok(())
    }

    /// Beam `i`'s bearing from the heading, rad: `−fov/2 + i·fov/(beams − 1)`.
    pub fn angle(&self, i: usize) -> f64 {
        let fov = self.fov_deg.to_radians();
        -fov / 2.0 + i as f64 * fov / (self.beams.max(2) - 1) as f64
    }

    /// Time between scans, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

/// One scan from `pose` into `out` (one range per beam, m): hits with noise, dropouts as 0.0,
/// nothing within range as the maximum range.
pub fn scan(
    p: &LidarParams,
    walls: &[Segment],
    pose: Pose,
    rng: &mut Rng,
    out: &mut [f32],
) -> Result<(), LidarError> {
    p.validate()?;
    if out.len() != p.beams {
        return Err(LidarError::Length {
            beams: p.beams,
            got: out.len(),
        });
    }
    if !(pose.x.is_finite() && pose.y.is_finite() && pose.heading.is_finite()) {
        return Err(LidarError::Pose);
    }
    let n = p.beams;
    let origin = pose.position();
    let first = p.angle(0);
    let step = (p.angle(n - 1) - first) / (n - 1) as f64;
    // The beams' directions by repeated rotation through one step (the rounding grows by
    // about 1e-16 a beam: 1e-13 rad across a scan), not a sine and cosine each.
    let mut dirs = [Vector2::zeros(); MAX_BEAMS];
    let (s0, c0) = (pose.heading + first).sin_cos();
    let (ss, cs) = step.sin_cos();
    let mut d = Vector2::new(c0, s0);
    for slot in &mut dirs[..n] {
        *slot = d;
        d = Vector2::new(d.x * cs - d.y * ss, d.x * ss + d.y * cs);
    }
    let mut ranges = [p.max_range_m; MAX_BEAMS];
    for wall in walls {
        if wall.distance(origin) >= p.max_range_m {
            continue;
        }
        let bearing = |q: Vector2<f64>| {
            let d = q - origin;
            wrap_angle(d.y.atan2(d.x) - pose.heading)
        };
        let (ba, bb) = (bearing(wall.a), bearing(wall.b));
        let span = wrap_angle(bb - ba);
        // The wall covers bearings [lo, lo + |span|] (|span| ≤ π: seen from outside its line).
        let lo = if span >= 0.0 { ba } else { bb };
        let e = wall.b - wall.a;
        for shift in [-TAU, 0.0, TAU] {
            let (a0, a1) = (lo + shift, lo + span.abs() + shift);
            // One beam of slack either side: the intersection test decides.
            let i0 = ((a0 - first) / step).floor() - 1.0;
            let i1 = ((a1 - first) / step).ceil() + 1.0;
            if i1 < 0.0 || i0 > (n - 1) as f64 {
                continue;
            }
            let (i0, i1) = (i0.max(0.0) as usize, (i1 as usize).min(n - 1));
            for i in i0..=i1 {
                if let Some(t) = super::hit(wall.a, e, origin, dirs[i]) {
                    ranges[i] = ranges[i].min(t);
                }
            }
        }
    }
    for (r, range) in out.iter_mut().zip(&ranges[..n]) {
        let dropped = p.dropout > 0.0 && rng.random::<f64>() < p.dropout;
        let noise = if p.noise_m > 0.0 {
            p.noise_m * gaussian(rng)
        } else {
            0.0
        };
        *r = if dropped {
            0.0
        } else if *range >= p.max_range_m {
            p.max_range_m as f32
        } else {
            (range + noise).clamp(0.0, p.max_range_m) as f32
        };
    }
    Ok(())
}
