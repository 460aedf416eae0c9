//! The simulated H₂Arm: tendon-driven joints that do not do quite what they are told.
//!
//! Per rotational joint `i`, motors `a` and `b` wind a tendon each way. The model keeps a
//! *drive angle* `p` (where the tendons would put the joint) and the joint angle `q`:
//! - **dead zone**: a motor turns at `sign(u)·max(|u| − dead_zone, 0)`: slow commands do
//!   nothing, and every command loses `dead_zone` rad/s (the LLC compensates with its nominal
//!   value);
//! - **non-repeatable gain**: the drive speed `TENDON_RATIO·(u_a − u_b)/2` is scaled by a random
//!   gain `1 + σ·N(0,1)` per joint, drawn anew every `gain_period_s`;
//! - **direction-dependent stiffness**: the drive is softer (`stiffness_down`) when a pitch
//!   joint moves down than up;
//! - **slack / backlash**: `q` follows `p` only once it leaves the band `p ± b`; the band `b`
//!   grows when both motors pay out tendon (common mode < 0) and shrinks when both wind, within
//!   `[slack_min, slack_max]`; inside the band gravity sags pitch joints toward `p − b`;
//! - **limits**: joints stop at [`JOINT_LIMITS`].
//!
//! The prismatic joint is driven directly: `q̇₄ = SCREW_LEAD·u₇·gain`, with the dead zone.
//! There are no encoders: the true joints are published for logs and tests only.

use rand::RngExt;
use runtime_core::message::{Command, Vector, Vector3};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

use super::kinematics::{
    HOME, JOINT_LIMITS, MOTORS, SCREW_LEAD, TENDON_RATIO, blob_in_camera, world_point,
};
use super::msgs::EpisodeSetup;
use super::task::start_position;

/// Parameters of [`Plant`] (see the module docs for the model).
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Motor speed below which a motor does not turn, rad/s.
    #[serde(default = "d::dead_zone")]
    pub dead_zone: f64,
    /// Standard deviation of the per-joint random gain.
    #[serde(default = "d::gain_sigma")]
    pub gain_sigma: f64,
    /// How long a random gain holds, s.
    #[serde(default = "d::gain_period")]
    pub gain_period_s: f64,
    /// Drive stiffness of pitch joints moving down, relative to up (1 = symmetric).
    #[serde(default = "d::stiffness_down")]
    pub stiffness_down: f64,
    /// Initial and smallest backlash half-band, rad.
    #[serde(default = "d::slack_min")]
    pub slack_min: f64,
    /// Largest backlash half-band, rad.
    #[serde(default = "d::slack_max")]
    pub slack_max: f64,
    /// Band growth per rad of tendon paid out by both motors (common mode).
    #[serde(default = "d::slack_gain")]
    pub slack_gain: f64,
    /// Gravity sag speed of a pitch joint inside its band, rad/s.
    #[serde(default = "d::sag")]
    pub sag_rate: f64,
    /// Initial error norm of an episode, m.
    #[serde(default = "d::initial_error")]
    pub initial_error: f64,
    /// Spread of the starting posture around home, rad (m for the prismatic joint: a tenth).
    #[serde(default = "d::posture_spread")]
    pub posture_spread: f64,
    /// Image fractions of the half field of view that make up a corner area `[min, max]`.
    #[serde(default = "d::corner_area")]
    pub corner_area: [f64; 2],
}

mod d {
    pub fn dead_zone() -> f64 {
        0.15
    }
    pub fn gain_sigma() -> f64 {
        0.15
    }
    pub fn gain_period() -> f64 {
        0.2
    }
    pub fn stiffness_down() -> f64 {
        0.8
    }
    pub fn slack_min() -> f64 {
        0.01
    }
    pub fn slack_max() -> f64 {
        0.06
    }
    pub fn slack_gain() -> f64 {
        0.05
    }
    pub fn sag() -> f64 {
        0.1
    }
    pub fn initial_error() -> f64 {
        0.18
    }
    pub fn posture_spread() -> f64 {
        0.05
    }
    pub fn corner_area() -> [f64; 2] {
        [0.4, 0.98]
    }
}

impl Params for PlantParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::non_negative("dead_zone", self.dead_zone)?;
        ParamError::non_negative("gain_sigma", self.gain_sigma)?;
        ParamError::positive("gain_period_s", self.gain_period_s)?;
        ParamError::positive("stiffness_down", self.stiffness_down)?;
        ParamError::non_negative("slack_min", self.slack_min)?;
        ParamError::non_negative("slack_gain", self.slack_gain)?;
        ParamError::non_negative("sag_rate", self.sag_rate)?;
        ParamError::positive("initial_error", self.initial_error)?;
        ParamError::non_negative("posture_spread", self.posture_spread)?;
        if !(self.slack_max.is_finite() && self.slack_max >= self.slack_min) {
            return Err(ParamError::new(
                "slack_max",
                "expected a finite number >= slack_min",
            ));
        }
        let [lo, hi] = self.corner_area;
        if !(0.0 < lo && lo <= hi && hi <= 1.2) {
            return Err(ParamError::new(
                "corner_area",
                "expected 0 < min <= max <= 1.2",
            ));
        }
        Ok(())
    }
}

/// The simulated arm; see the module docs.
pub struct Plant {
    p: PlantParams,
    motors: Input<Command>,
    setup: Input<EpisodeSetup>,
    blob_out: Output<Vector3>,
    joints_out: Output<Vector>,
    q: [f64; 4],
    drive: [f64; 3],
    slack: [f64; 3],
    gain: [f64; 4],
    gain_until: Time,
    blob: [f64; 3],
    last: Option<Time>,
    /// Motor commands refused (non-finite or of the wrong size).
    pub refused: u64,
}

impl Plant {
    /// True joint angles.
    pub fn joints(&self) -> [f64; 4] {
        self.q
    }

    fn step(&mut self, u: &[f64; MOTORS], dt: f64) {
        let dz = |v: f64| v.signum() * (v.abs() - self.p.dead_zone).max(0.0);
        for i in 0..3 {
            let (ua, ub) = (dz(u[2 * i]), dz(u[2 * i + 1]));
            let mut v = TENDON_RATIO * (ua - ub) / 2.0 * self.gain[i];
            if i > 0 && v < 0.0 {
                v *= self.p.stiffness_down;
            }
            let common = TENDON_RATIO * (ua + ub) / 2.0;
            self.slack[i] = (self.slack[i] - self.p.slack_gain * common * dt)
                .clamp(self.p.slack_min, self.p.slack_max);
            let [lo, hi] = JOINT_LIMITS[i];
            self.drive[i] = (self.drive[i] + v * dt).clamp(lo - self.slack[i], hi + self.slack[i]);
            let (low, high) = (self.drive[i] - self.slack[i], self.drive[i] + self.slack[i]);
            if i > 0 {
                self.q[i] -= self.p.sag_rate * dt; // gravity takes up the slack
            }
            self.q[i] = self.q[i].clamp(low, high).clamp(lo, hi);
        }
        let [lo, hi] = JOINT_LIMITS[3];
        self.q[3] = (self.q[3] + SCREW_LEAD * dz(u[6]) * self.gain[3] * dt).clamp(lo, hi);
    }

    fn place(&mut self, ctx: &mut Context, corner: u64) {
        let spread = self.p.posture_spread;
        for (k, q) in self.q.iter_mut().enumerate() {
            let s = if k == 3 { spread / 10.0 } else { spread };
            *q = HOME[k] + s * (2.0 * ctx.rng().random::<f64>() - 1.0);
        }
        self.drive = [self.q[0], self.q[1], self.q[2]];
        self.slack = [self.p.slack_min; 3];
        let [lo, hi] = self.p.corner_area;
        let fx = lo + (hi - lo) * ctx.rng().random::<f64>();
        let fy = lo + (hi - lo) * ctx.rng().random::<f64>();
        let r = start_position(corner, fx, fy, self.p.initial_error);
        self.blob = world_point(&self.q, &r);
        self.gain = [1.0; 4];
        self.gain_until = Time::ZERO;
        self.last = None;
    }
}

impl Actor for Plant {
    type Params = PlantParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Command>("motors", "7 motor speeds, rad/s"),
        PortSpec::latest::<EpisodeSetup>("setup", "start corner of the episode"),
        PortSpec::output::<Vector3>("blob", "true blob position in the camera frame, m"),
        PortSpec::output::<Vector>(
            "joints",
            "true joint positions (no encoder: logs and tests only)",
        ),
    ];

    fn build(p: PlantParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            motors: ports.input("motors")?,
            setup: ports.input("setup")?,
            blob_out: ports.output("blob")?,
            joints_out: ports.output("joints")?,
            q: HOME,
            drive: [HOME[0], HOME[1], HOME[2]],
            slack: [p.slack_min; 3],
            gain: [1.0; 4],
            gain_until: Time::ZERO,
            blob: world_point(&HOME, &start_position(1, 0.8, 0.8, p.initial_error)),
            last: None,
            refused: 0,
            p,
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.place(ctx, 1);
        Ok(())
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let now = ctx.now();
        if now >= self.gain_until {
            for g in &mut self.gain {
                *g = (1.0 + self.p.gain_sigma * ctx.gaussian()).max(0.0);
            }
            self.gain_until = now.after(std::time::Duration::from_secs_f64(self.p.gain_period_s));
        }
        let mut u = [0.0; MOTORS];
        if let Some(cmd) = self.motors.latest() {
            let values = cmd.as_slice();
            if values.len() == MOTORS && values.iter().all(|v| v.is_finite()) {
                u.copy_from_slice(values);
            } else {
                self.refused += 1;
            }
        }
        if let Some(last) = self.last {
            let dt = now.since(last).as_secs_f64();
            if dt > 0.0 {
                self.step(&u, dt);
            }
        }
        self.last = Some(now);
        self.blob_out.publish(Vector3 {
            xyz: blob_in_camera(&self.q, &self.blob),
            ..Default::default()
        })?;
        self.joints_out.publish(Vector::from_slice(&self.q))?;
        Ok(())
    }

    fn reset(&mut self, ctx: &mut Context) {
        let corner = self.setup.latest().map_or(1, |s| s.corner.clamp(1, 4));
        self.place(ctx, corner);
        self.motors.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::h2arm::kinematics::{joint_rates_for_motors, motors_for_joint_rates};

    fn plant() -> Plant {
        let t = runtime_core::transport::inproc::InProcess::new();
        let mut ports = Ports::for_test(
            "t",
            "plant",
            Plant::PORTS,
            &[],
            t,
            runtime_core::Clock::sim(),
        );
        let params: PlantParams = serde_json::from_str("{}").expect("defaults");
        Plant::build(params, &mut ports).expect("build")
    }

    #[test]
    fn nominal_commands_move_joints_roughly_as_the_model_says() {
        let mut p = plant();
        p.p.dead_zone = 0.0;
        p.p.slack_min = 0.0;
        p.slack = [0.0; 3];
        p.p.sag_rate = 0.0;
        p.p.stiffness_down = 1.0;
        let qd = [0.2, 0.1, -0.1, 0.01];
        let u = motors_for_joint_rates(&qd);
        assert_eq!(joint_rates_for_motors(&u), qd);
        let q0 = p.q;
        for _ in 0..100 {
            p.step(&u, 0.01);
        }
        for k in 0..4 {
            assert!(
                (p.q[k] - q0[k] - qd[k]).abs() < 1e-9,
                "joint {k}: moved {} for {}",
                p.q[k] - q0[k],
                qd[k]
            );
        }
    }

    #[test]
    fn backlash_swallows_small_reversals_and_dead_zone_small_commands() {
        let mut p = plant();
        p.p.sag_rate = 0.0;
        p.slack = [0.03; 3];
        let q0 = p.q;
        // 0.02 rad of drive travel stays inside a 0.03 rad band.
        let u = motors_for_joint_rates(&[0.2, 0.0, 0.0, 0.0]);
        for _ in 0..10 {
            p.step(&u, 0.01);
        }
        assert!(
            (p.q[0] - q0[0]).abs() < 1e-12,
            "inside the band the joint does not move"
        );
        // A command under the dead zone does nothing at all.
        let tiny = [0.1, -0.1, 0.0, 0.0, 0.0, 0.0, 0.1];
        assert!(tiny.iter().all(|u: &f64| u.abs() < p.p.dead_zone));
        let drive = p.drive;
        p.step(&tiny, 1.0);
        assert_eq!(p.drive, drive);
    }

    #[test]
    fn paying_out_both_tendons_adds_slack_and_pitch_joints_sag() {
        let mut p = plant();
        let both_out = [-3.0, -3.0, -3.0, -3.0, -3.0, -3.0, 0.0];
        for _ in 0..200 {
            p.step(&both_out, 0.01);
        }
        assert!(
            p.slack.iter().all(|s| (*s - p.p.slack_max).abs() < 1e-9),
            "{:?}",
            p.slack
        );
        assert!(
            p.q[1] < p.drive[1],
            "the shoulder sags to the low side of its band"
        );
    }

    #[test]
    fn joints_stay_within_limits() {
        let mut p = plant();
        let u = [6.0, -6.0, 6.0, -6.0, 6.0, -6.0, 6.0];
        for _ in 0..2000 {
            p.step(&u, 0.01);
        }
        for k in 0..4 {
            assert!(p.q[k] >= JOINT_LIMITS[k][0] - 1e-12 && p.q[k] <= JOINT_LIMITS[k][1] + 1e-12);
        }
    }
}
