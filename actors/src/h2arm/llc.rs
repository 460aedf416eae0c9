//! The actuator: H₂Arm's low-level control (LLC).
//!
//! Takes the active controller's command — a Cartesian error rate η (BSP, CDL), turned into
//! joint speeds by inverse kinematics at the dead-reckoned posture and the latest measurement,
//! then into motor speeds by the nominal motor model; or motor speeds directly (MDL) — and sends
//! motor speeds to the arm:
//! - **dead-zone compensation**: each non-zero motor command is pushed out by the nominal dead
//!   zone (`sign(u)·(|u| + dead_zone)`), the inverse of the motors' dead band;
//! - **saturation**: the motor vector is scaled down as a whole so no motor exceeds
//!   `motor_max` (the direction of motion is kept);
//! - **watchdog**: when the active controller's last command is older than `watchdog_ms`, the
//!   motors are stopped (and the stop counted), so a controller that dies or stalls leaves the
//!   arm still, not running away;
//! - **dead reckoning**: integrates the joint speeds the nominal model expects into `q̄`, the
//!   only posture estimate there is (no encoders), published for the estimator.

use runtime_core::message::{Command, CommandMode, Vector};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
    Time,
};
use serde::Deserialize;

use super::kinematics::{
    HOME, JOINT_LIMITS, MOTOR_MAX, MOTORS, inverse_kinematics, joint_rates_for_motors,
    motors_for_joint_rates,
};
use super::msgs::{BlobObservation, EpisodeSetup};

/// Parameters of [`LowLevelControl`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LlcParams {
    /// Stop the motors when the active command is older than this, ms.
    #[serde(default = "d::watchdog")]
    pub watchdog_ms: f64,
    /// Largest motor speed, rad/s.
    #[serde(default = "d::motor_max")]
    pub motor_max: f64,
    /// Damping of the inverse kinematics' least squares.
    #[serde(default = "d::damping")]
    pub ik_damping: f64,
    /// The motors' nominal dead band, compensated, rad/s.
    #[serde(default = "d::dead_zone")]
    pub dead_zone: f64,
}

mod d {
    pub fn watchdog() -> f64 {
        600.0
    }
    pub fn motor_max() -> f64 {
        super::MOTOR_MAX
    }
    pub fn damping() -> f64 {
        0.01
    }
    pub fn dead_zone() -> f64 {
        0.15
    }
}

impl Params for LlcParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::positive("watchdog_ms", self.watchdog_ms)?;
        ParamError::positive("motor_max", self.motor_max)?;
        ParamError::non_negative("ik_damping", self.ik_damping)?;
        ParamError::non_negative("dead_zone", self.dead_zone)
    }
}

/// Scales `u` so that no entry exceeds `max` in magnitude.
pub fn saturate(u: &mut [f64; MOTORS], max: f64) {
    let peak = u.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    if peak > max {
        let s = max / peak;
        u.iter_mut().for_each(|v| *v *= s);
    }
}

/// Motor speeds for a Cartesian error rate `eta` at posture `q` with the blob at `r`.
pub fn motors_for_cartesian(
    q: &[f64; 4],
    r: &[f64; 3],
    eta: &[f64; 3],
    damping: f64,
    max: f64,
) -> [f64; MOTORS] {
    let qd = inverse_kinematics(q, r, eta, damping);
    let mut u = motors_for_joint_rates(&qd);
    saturate(&mut u, max);
    u
}

/// The LLC actor; see the module docs.
pub struct LowLevelControl {
    p: LlcParams,
    teacher: Input<Command>,
    policy: Input<Command>,
    setup: Input<EpisodeSetup>,
    observation: Input<BlobObservation>,
    motors: Output<Command>,
    reference: Output<Command>,
    joints: Output<Vector>,
    q_est: [f64; 4],
    last_tick: Option<Time>,
    last_r: [f64; 3],
    /// Times the watchdog stopped the motors.
    pub watchdog_stops: u64,
    stopped: bool,
    /// Commands refused (wrong size, non-finite, unknown mode).
    pub refused: u64,
}

impl LowLevelControl {
    fn command_motors(&mut self, cmd: &Command) -> Option<[f64; MOTORS]> {
        let v = cmd.as_slice();
        if !v.iter().all(|x| x.is_finite()) {
            return None;
        }
        match (cmd.mode, v.len()) {
            (m, 3) if m == CommandMode::Cartesian as u32 => {
                let eta = [v[0], v[1], v[2]];
                Some(motors_for_cartesian(
                    &self.q_est,
                    &self.last_r,
                    &eta,
                    self.p.ik_damping,
                    self.p.motor_max,
                ))
            }
            (m, MOTORS) if m == CommandMode::Velocity as u32 => {
                let mut u = [0.0; MOTORS];
                u.copy_from_slice(v);
                saturate(&mut u, self.p.motor_max);
                Some(u)
            }
            _ => None,
        }
    }
}

impl Actor for LowLevelControl {
    type Params = LlcParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Command>("teacher", "the BSP teacher's Cartesian command").optional(),
        PortSpec::latest::<Command>("policy", "the policy's Cartesian or motor command").optional(),
        PortSpec::latest::<EpisodeSetup>("setup", "who drives"),
        PortSpec::latest::<BlobObservation>(
            "observation",
            "latest measurement, for inverse kinematics",
        ),
        PortSpec::output::<Command>(
            "motors",
            "7 motor speeds to the arm (dead zone compensated), rad/s",
        ),
        PortSpec::output::<Command>(
            "reference",
            "u*: the motor speeds the motor model asks for, before compensation",
        ),
        PortSpec::output::<Vector>("joints", "dead-reckoned joint estimate q̄"),
    ];

    fn build(p: LlcParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            teacher: ports.input("teacher")?,
            policy: ports.input("policy")?,
            setup: ports.input("setup")?,
            observation: ports.input("observation")?,
            motors: ports.output("motors")?,
            reference: ports.output("reference")?,
            joints: ports.output("joints")?,
            q_est: HOME,
            last_tick: None,
            last_r: [0.0, 0.0, 0.2],
            watchdog_stops: 0,
            stopped: true,
            refused: 0,
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let now = ctx.now();
        if let Some(obs) = self.observation.latest()
            && obs.visible == 1
            && obs.r.iter().all(|v| v.is_finite())
        {
            self.last_r = obs.r;
        }
        let controller = self.setup.latest().map_or(0, |s| s.controller);
        let cmd = if controller == 0 {
            self.teacher.latest().copied()
        } else {
            self.policy.latest().copied()
        };
        let watchdog = std::time::Duration::from_secs_f64(self.p.watchdog_ms / 1000.0);
        let fresh = cmd.filter(|c| now.since(Time(c.header.stamp_ns)) <= watchdog);
        let u = match fresh {
            Some(c) => match self.command_motors(&c) {
                Some(u) => {
                    self.stopped = false;
                    u
                }
                None => {
                    self.refused += 1;
                    [0.0; MOTORS]
                }
            },
            None => {
                if !self.stopped {
                    self.watchdog_stops += 1;
                    self.stopped = true;
                }
                [0.0; MOTORS]
            }
        };
        if let Some(last) = self.last_tick {
            let dt = now.since(last).as_secs_f64();
            let qd = joint_rates_for_motors(&u);
            for k in 0..4 {
                self.q_est[k] =
                    (self.q_est[k] + qd[k] * dt).clamp(JOINT_LIMITS[k][0], JOINT_LIMITS[k][1]);
            }
        }
        self.last_tick = Some(now);
        let mut sent = u;
        for v in &mut sent {
            if v.abs() > 1e-9 {
                *v = v.signum()
                    * (v.abs() + self.p.dead_zone).min(self.p.motor_max + self.p.dead_zone);
            }
        }
        self.reference
            .publish(Command::new(CommandMode::Velocity, &u))?;
        self.motors
            .publish(Command::new(CommandMode::Velocity, &sent))?;
        self.joints.publish(Vector::from_slice(&self.q_est))?;
        Ok(())
    }

    fn reset(&mut self, _ctx: &mut Context) {
        self.q_est = HOME;
        self.last_tick = None;
        self.stopped = true;
        self.teacher.clear();
        self.policy.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use runtime_core::actor::RunControl;
    use runtime_core::transport::inproc::InProcess;
    use runtime_core::transport::{InputMode, TopicKey, Transport};
    use runtime_core::{Clock, Message};
    use std::sync::Arc;

    #[test]
    fn the_watchdog_stops_the_motors_when_commands_stop() {
        let (t, clock) = (InProcess::new(), Clock::sim());
        let key = |a: &str, p: &str| TopicKey::new("t", a, p);
        let inputs = [
            ("teacher", key("tracker", "command")),
            ("setup", key("study", "setup")),
            ("observation", key("camera", "observation")),
        ];
        let mut ports = Ports::for_test(
            "t",
            "llc",
            LowLevelControl::PORTS,
            &inputs,
            t.clone(),
            clock.clone(),
        );
        let params: LlcParams = serde_json::from_str("{}").expect("defaults");
        let mut llc = LowLevelControl::build(params, &mut ports).expect("build");
        let mut motors = t
            .subscriber::<Command>(&key("llc", "motors"), InputMode::Latest, None)
            .expect("sub");
        let mut teacher = t
            .publisher::<Command>(&key("tracker", "command"))
            .expect("pub");
        let mut ctx = Context::new(
            "llc",
            1,
            clock.clone(),
            None,
            Arc::new(RunControl::default()),
        );
        let mut cmd = Command::new(CommandMode::Cartesian, &[0.05, 0.0, 0.0]);
        cmd.header_mut().stamp_ns = 0;
        teacher.send(&cmd).expect("send");
        let mut obs = t
            .publisher::<BlobObservation>(&key("camera", "observation"))
            .expect("pub");
        obs.send(&BlobObservation {
            r: [0.05, 0.0, 0.2],
            visible: 1,
            visible_fraction: 1.0,
            ..Default::default()
        })
        .expect("send");
        llc.tick(&mut ctx).expect("tick");
        let moving = motors.try_recv().expect("motors");
        assert!(
            moving.as_slice().iter().any(|u| u.abs() > 0.0),
            "a fresh command moves the motors"
        );
        clock.set(Time(700_000_000)); // past the 600 ms watchdog
        llc.tick(&mut ctx).expect("tick");
        let stopped = motors.try_recv().expect("motors");
        assert!(stopped.as_slice().iter().all(|u| *u == 0.0), "{stopped:?}");
        assert_eq!(llc.watchdog_stops, 1);
        // Garbage is refused and counted, and stops the motors too.
        let mut bad = Command::new(CommandMode::Cartesian, &[f64::NAN, 0.0, 0.0]);
        bad.header_mut().stamp_ns = 700_000_000;
        teacher.send(&bad).expect("send");
        llc.tick(&mut ctx).expect("tick");
        assert_eq!(llc.refused, 1);
        assert!(
            motors
                .try_recv()
                .expect("motors")
                .as_slice()
                .iter()
                .all(|u| *u == 0.0)
        );
    }

    #[test]
    fn saturation_keeps_the_direction() {
        let mut u = [12.0, -6.0, 3.0, 0.0, 0.0, 0.0, 1.0];
        saturate(&mut u, 6.0);
        assert_eq!(u, [6.0, -3.0, 1.5, 0.0, 0.0, 0.0, 0.5]);
    }
}
