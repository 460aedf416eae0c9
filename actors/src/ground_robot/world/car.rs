//! The robot: a 1/10-scale car as a kinematic bicycle model about its rear axle, with the
//! steering servo's lag and rate limit and a speed loop's lag and acceleration limit.
//!
//! At walking pace on a hard floor a small car's tyres barely slip, so the kinematic model
//! (the rear axle moves along its heading, turning at `v·tan δ / L`) is what the paper's
//! platform does; what makes the commands matter over time is the actuators: a hobby servo
//! reaches a new wheel angle only after a lag and no faster than its slew rate, and the
//! motor's speed loop follows a speed command with its own lag. Each step integrates the
//! motion exactly along the arc that the step's speed and wheel angle describe, so a steady
//! turn closes on a circle of [`turning_radius`] at any step length.

use super::{Pose, Segment, Vector2, clearance};

/// Why car parameters were refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum CarError {
    /// A length, limit or time constant that must be positive is not (or is not finite).
    #[error("{field} must be positive and finite, got {value}")]
    NotPositive {
        /// The [`CarParams`] field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A steering limit of 90° or more: `tan δ` is unbounded there.
    #[error("max_steer_deg must be below 90, got {0}")]
    SteerTooLarge(f64),
}

/// The car's geometry and actuator limits.
#[derive(Clone, Copy, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CarParams {
    /// Front to rear axle, m.
    pub wheelbase_m: f64,
    /// Largest wheel angle either way, degrees.
    pub max_steer_deg: f64,
    /// The steering servo's first-order time constant, s.
    pub steer_tau_s: f64,
    /// The servo's slew rate limit, degrees per second.
    pub max_steer_rate_deg_s: f64,
    /// Largest speed either way, m/s.
    pub max_speed_mps: f64,
    /// Largest acceleration or braking, m/s².
    pub max_accel_mps2: f64,
    /// The speed loop's first-order time constant, s.
    pub speed_tau_s: f64,
    /// The collision circle's radius, m, centred midway between the axles.
    pub radius_m: f64,
}

impl Default for CarParams {
    /// A 1/10-scale race-car chassis (the F1TENTH class of the paper's platform).
    fn default() -> Self {
        Self {
            // The Traxxas Slash 4×4 chassis most 1/10 research cars are built on.
            wheelbase_m: 0.33,
            // Its steering knuckles' stop: a 0.71 m turning radius.
            max_steer_deg: 25.0,
            // A standard hobby servo settles a small step in a few tenths of a second.
            steer_tau_s: 0.08,
            // A 0.16 s/60° servo, slowed by the steering linkage's load.
            max_steer_rate_deg_s: 300.0,
            // The car can go far faster; this is the motor controller's cap for indoor work.
            max_speed_mps: 2.0,
            // Brushless motors on a light car; capped so that the tyres do not spin.
            max_accel_mps2: 2.0,
            // The electronic speed controller's loop.
            speed_tau_s: 0.2,
            // Half the 0.45 m × 0.3 m body's diagonal would overstate its width; a circle
            // midway between the axles, 0.18 m, covers the body up to the bumpers' corners.
            radius_m: 0.18,
        }
    }
}

impl CarParams {
    /// Positive, finite values, and a steering limit below 90°.
    pub fn validate(&self) -> Result<(), CarError> {
        let fields = [
            ("wheelbase_m", self.wheelbase_m),
            ("max_steer_deg", self.max_steer_deg),
            ("steer_tau_s", self.steer_tau_s),
            ("max_steer_rate_deg_s", self.max_steer_rate_deg_s),
            ("max_speed_mps", self.max_speed_mps),
            ("max_accel_mps2", self.max_accel_mps2),
            ("speed_tau_s", self.speed_tau_s),
            ("radius_m", self.radius_m),
        ];
        if let Some(&(field, value)) = fields.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(CarError::NotPositive { field, value });
        }
        if self.max_steer_deg >= 90.0 {
            return Err(CarError::SteerTooLarge(self.max_steer_deg));
        }
        Ok(())
    }

    /// The steering limit, rad.
    pub fn max_steer(&self) -> f64 {
        self.max_steer_deg.to_radians()
    }
}

/// The radius (m) of the circle the rear axle drives at wheel angle `steer_rad`: `L / tan δ`,
/// infinite when straight.
pub fn turning_radius(p: &CarParams, steer_rad: f64) -> f64 {
    let t = steer_rad.tan().abs();
    if t == 0.0 {
        f64::INFINITY
    } else {
        p.wheelbase_m / t
    }
}

/// The car's state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Car {
    /// The rear axle's midpoint and the heading.
    pub pose: Pose,
    /// Speed along the heading, m/s (negative backwards).
    pub speed: f64,
    /// The front wheels' actual angle, rad (left positive).
    pub steer: f64,
}

impl Car {
    /// A car standing at `pose`, wheels straight.
    pub fn new(pose: Pose) -> Car {
        Car {
            pose,
            speed: 0.0,
            steer: 0.0,
        }
    }

    /// Advances `dt` seconds under a wheel-angle and a speed command. Commands are clamped
    /// to the limits; a non-finite command counts as straight and stop (a dropped link), and
    /// a non-positive or non-finite `dt` changes nothing.
    pub fn step(&mut self, p: &CarParams, steer_cmd_rad: f64, speed_cmd_mps: f64, dt: f64) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let (steer_cmd, speed_cmd) = if steer_cmd_rad.is_finite() && speed_cmd_mps.is_finite() {
            (steer_cmd_rad, speed_cmd_mps)
        } else {
            (0.0, 0.0)
        };
        let max_steer = p.max_steer();
        let steer_cmd = steer_cmd.clamp(-max_steer, max_steer);
        let speed_cmd = speed_cmd.clamp(-p.max_speed_mps, p.max_speed_mps);
        // Exact first-order responses over the step, then the rate limits.
        let lag = |tau: f64| 1.0 - (-dt / tau).exp();
        let max_dsteer = p.max_steer_rate_deg_s.to_radians() * dt;
        let dsteer = ((steer_cmd - self.steer) * lag(p.steer_tau_s)).clamp(-max_dsteer, max_dsteer);
        self.steer = (self.steer + dsteer).clamp(-max_steer, max_steer);
        let max_dv = p.max_accel_mps2 * dt;
        let dv = ((speed_cmd - self.speed) * lag(p.speed_tau_s)).clamp(-max_dv, max_dv);
        self.speed += dv;
        // Along the arc of this step's speed and wheel angle.
        let distance = self.speed * dt;
        let turn = distance * self.steer.tan() / p.wheelbase_m;
        let h = self.pose.heading;
        let (dx, dy) = if turn.abs() < 1e-9 {
            let mid = h + turn / 2.0;
            (distance * mid.cos(), distance * mid.sin())
        } else {
            let r = distance / turn;
            (
                r * ((h + turn).sin() - h.sin()),
                r * (h.cos() - (h + turn).cos()),
            )
        };
        self.pose.x += dx;
        self.pose.y += dy;
        self.pose.heading = super::wrap_angle(h + turn);
    }

    /// The collision circle's centre: midway between the axles.
    pub fn centre(&self, p: &CarParams) -> Vector2<f64> {
        self.pose.position() + self.pose.direction() * (p.wheelbase_m / 2.0)
    }

    /// Where the LIDAR sits: on the front axle, facing forward (where the paper's platform,
    /// like most 1/10 cars, mounts its Hokuyo).
    pub fn lidar_pose(&self, p: &CarParams) -> Pose {
        let at = self.pose.position() + self.pose.direction() * p.wheelbase_m;
        Pose {
            x: at.x,
            y: at.y,
            heading: self.pose.heading,
        }
    }

    /// Whether the collision circle touches a wall.
    pub fn collides(&self, p: &CarParams, walls: &[Segment]) -> bool {
        clearance(walls, self.centre(p)) <= p.radius_m
    }
}
