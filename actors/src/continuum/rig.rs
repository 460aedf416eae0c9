//! The physical rig as actors: the robot with its motors, the tip camera, and the operator who
//! demonstrates.
//!
//! - [`Plant`] (`continuum.plant`): integrates the motors at its rate towards the newest rod
//!   set-point it has (from the controller or the operator, whichever was published last) and
//!   publishes the true tip and the encoders. Reset puts every rod back to rest.
//! - [`Camera`] (`continuum.camera`): the ArUco marker's position, with Gaussian noise, at its
//!   rate (15 Hz in the paper).
//! - [`OperatorActor`] (`continuum.operator`): while the study collects, plays the operator
//!   ([`super::demos::Operator`]) and sends rod set-points; otherwise silent.

use runtime_core::message::{Command, CommandMode, Vector3};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::demos::{Operator, OperatorParams};
use super::msgs::{EpisodeSetup, Phase};
use super::robot::{Actuators, RobotParams, tip};

/// Parameters of [`Plant`].
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// The robot.
    #[serde(default)]
    pub robot: RobotParams,
}

impl Params for PlantParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.robot.validate("robot.")
    }
}

/// The simulated robot; see the module docs.
pub struct Plant {
    p: PlantParams,
    command: Input<Command>,
    demonstration: Input<Command>,
    tip_out: Output<Vector3>,
    encoders: Output<Vector3>,
    actuators: Actuators,
    set_point: [f64; 3],
    set_at: u64,
    refused: u64,
}

impl Plant {
    fn take(&mut self, cmd: Option<Command>) {
        let Some(cmd) = cmd else { return };
        if cmd.header.stamp_ns < self.set_at {
            return;
        }
        let v = cmd.as_slice();
        if cmd.mode != CommandMode::Position as u32
            || v.len() != 3
            || !v.iter().all(|x| x.is_finite())
        {
            self.refused += 1;
            if self.refused.is_power_of_two() {
                tracing::warn!("plant: refused {} malformed rod commands", self.refused);
            }
            return;
        }
        self.set_at = cmd.header.stamp_ns;
        self.set_point = [v[0], v[1], v[2]];
    }
}

impl Actor for Plant {
    type Params = PlantParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Command>("command", "rod set-points from the controller, m").optional(),
        PortSpec::latest::<Command>("demonstration", "rod set-points from the operator, m")
            .optional(),
        PortSpec::output::<Vector3>("tip", "the true tip position, m"),
        PortSpec::output::<Vector3>("encoders", "motor-side rod displacements, m"),
    ];

    fn build(p: PlantParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            command: ports.input("command")?,
            demonstration: ports.input("demonstration")?,
            tip_out: ports.output("tip")?,
            encoders: ports.output("encoders")?,
            actuators: Actuators::rest(),
            set_point: [0.0; 3],
            set_at: 0,
            refused: 0,
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let dt = ctx.period().map_or(0.01, |d| d.as_secs_f64());
        let (a, b) = (self.command.recv(), self.demonstration.recv());
        self.take(a);
        self.take(b);
        self.actuators.step(&self.p.robot, &self.set_point, dt);
        let x = tip(&self.p.robot, &self.actuators.rod);
        self.tip_out.publish(Vector3 {
            xyz: x,
            ..Default::default()
        })?;
        self.encoders.publish(Vector3 {
            xyz: self.actuators.motor,
            ..Default::default()
        })?;
        Ok(())
    }

    fn reset(&mut self, ctx: &mut Context) {
        self.actuators = Actuators::rest();
        self.set_point = [0.0; 3];
        // Commands from before the reset are stale.
        self.set_at = ctx.now().as_nanos();
        self.command.clear();
        self.demonstration.clear();
    }
}

/// Parameters of [`Camera`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraParams {
    /// Standard deviation of the marker position per axis, m.
    #[serde(default = "default_noise")]
    pub noise_m: f64,
}

fn default_noise() -> f64 {
    1e-4
}

impl Params for CameraParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::non_negative("noise_m", self.noise_m)
    }
}

/// The tip camera; see the module docs.
pub struct Camera {
    p: CameraParams,
    truth: Input<Vector3>,
    observation: Output<Vector3>,
}

impl Actor for Camera {
    type Params = CameraParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Vector3>("truth", "the true tip, m"),
        PortSpec::output::<Vector3>("observation", "the measured tip, m"),
    ];

    fn build(p: CameraParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            truth: ports.input("truth")?,
            observation: ports.output("observation")?,
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let Some(truth) = self.truth.latest().copied() else {
            return Ok(());
        };
        let mut xyz = truth.xyz;
        for v in &mut xyz {
            *v += self.p.noise_m * ctx.gaussian();
        }
        self.observation.publish(Vector3 {
            xyz,
            ..Default::default()
        })?;
        Ok(())
    }
}

/// Parameters of [`OperatorActor`].
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OperatorActorParams {
    /// The demonstration space and the operator's pace.
    #[serde(default)]
    pub operator: OperatorParams,
}

impl Params for OperatorActorParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.operator.validate("operator.")
    }
}

/// The demonstrating operator; see the module docs.
pub struct OperatorActor {
    setup: Input<EpisodeSetup>,
    command: Output<Command>,
    operator: Operator,
}

impl Actor for OperatorActor {
    type Params = OperatorActorParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<EpisodeSetup>("setup", "the study's phase"),
        PortSpec::output::<Command>("command", "rod set-points, m"),
    ];

    fn build(p: OperatorActorParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            setup: ports.input("setup")?,
            command: ports.output("command")?,
            operator: Operator::new(p.operator),
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let collecting = self
            .setup
            .latest()
            .is_some_and(|s| Phase::from_u64(s.phase) == Some(Phase::Collect));
        if !collecting {
            return Ok(());
        }
        let dt = ctx.period().map_or(1.0 / 15.0, |d| d.as_secs_f64());
        let q = self.operator.step(dt, ctx.rng());
        self.command
            .publish(Command::new(CommandMode::Position, &q))?;
        Ok(())
    }
}
