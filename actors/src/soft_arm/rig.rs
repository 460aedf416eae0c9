//! The physical rig as actors: the arm with its valves, the motion capture, and the babbler.
//!
//! - [`PlantActor`] (`soft_arm.plant`): integrates the arm ([`super::plant::Plant`]) at its
//!   rate towards the newest pressures it has (from the policy or the babbler, whichever was
//!   published last) and publishes the true points. A reset puts the arm back to rest with the
//!   episode's payload. In an episode on the learned arm it ignores the policy and rests.
//! - [`Mocap`] (`soft_arm.mocap`): the two tracked points as three noisy markers' centroids
//!   ([`super::mocap`]), at its rate (10 Hz, the same as actuation, §II). A centroid of a
//!   120° ring is the section's centre whatever the section's orientation, so the sensor needs
//!   the true points only.
//! - [`Babbler`] (`soft_arm.babbler`): while the study babbles, one babbling step of the
//!   pressures per tick ([`super::plant::babble_step`], ±20 % of the range, §III-A), each
//!   paired with the positions measured just before it into a [`BabbleSample`] for the
//!   trainer. Each data set starts at rest with zero pressure.

use nalgebra::Isometry3;
use runtime_core::message::{Command, CommandMode};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::dataset::TAU_DIM;
use super::mocap::{MocapParams, observe};
use super::msgs::{BabbleSample, Environment, EpisodeSetup, Phase, Points};
use super::plant::babble::BABBLE_DELTA_KPA;
use super::plant::{Plant, PlantParams, babble_step};

/// Parameters of [`PlantActor`].
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantActorParams {
    /// The arm.
    #[serde(default)]
    pub plant: PlantParams,
}

impl Params for PlantActorParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.plant.validate("plant.")
    }
}

/// The simulated arm; see the module docs.
pub struct PlantActor {
    command: Input<Command>,
    babble: Input<Command>,
    setup: Input<EpisodeSetup>,
    truth: Output<Points>,
    arm: Plant,
    set_at: u64,
    refused: u64,
}

impl PlantActor {
    fn take(&mut self, cmd: Option<Command>) {
        let Some(cmd) = cmd else { return };
        if cmd.header.stamp_ns < self.set_at {
            return;
        }
        let v = cmd.as_slice();
        let well_formed = cmd.mode == CommandMode::Effort as u32 && v.len() == TAU_DIM;
        // `Plant::command` refuses non-finite or out-of-range pressures and keeps the last.
        if !well_formed || self.arm.command(&std::array::from_fn(|i| v[i])).is_err() {
            self.refused += 1;
            if self.refused.is_power_of_two() {
                tracing::warn!(
                    "soft arm plant: refused {} malformed pressure commands",
                    self.refused
                );
            }
            return;
        }
        self.set_at = cmd.header.stamp_ns;
    }

    /// Pressure commands refused so far.
    pub fn refused(&self) -> u64 {
        self.refused
    }
}

impl Actor for PlantActor {
    type Params = PlantActorParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Command>("command", "pressures from the policy, kPa").optional(),
        PortSpec::latest::<Command>("babble", "pressures from the babbler, kPa").optional(),
        PortSpec::latest::<EpisodeSetup>("setup", "the episode's payload").optional(),
        PortSpec::output::<Points>("truth", "the true points, m"),
    ];

    fn build(p: PlantActorParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let arm = Plant::new(&p.plant, 0.0).map_err(|e| BuildError::Invalid(e.to_string()))?;
        Ok(Self {
            command: ports.input("command")?,
            babble: ports.input("babble")?,
            setup: ports.input("setup")?,
            truth: ports.output("truth")?,
            arm,
            set_at: 0,
            refused: 0,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let dt = ctx.period().map_or(0.02, |d| d.as_secs_f64());
        let on_learned = self.setup.latest().is_some_and(|s| {
            Phase::from_u64(s.phase) == Some(Phase::Run)
                && Environment::from_u32(s.environment) == Some(Environment::Learned)
        });
        let (policy, babble) = (self.command.recv(), self.babble.recv());
        if !on_learned {
            self.take(policy);
        }
        self.take(babble);
        self.arm.advance(dt);
        let p = self.arm.points();
        self.truth.publish(Points {
            ee: p.ee,
            mid: p.mid,
            ..Default::default()
        })?;
        Ok(())
    }

    fn reset(&mut self, ctx: &mut Context) {
        let payload_kg = self.setup.latest().map_or(0.0, |s| s.payload_g * 1e-3);
        if let Err(e) = self.arm.set_payload(payload_kg) {
            tracing::warn!("soft arm plant: {e}; keeping {} kg", self.arm.payload_kg());
        }
        self.arm.rest();
        // Commands from before the reset are stale.
        self.set_at = ctx.now().as_nanos();
        self.command.clear();
        self.babble.clear();
    }
}

/// Parameters of [`Mocap`].
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MocapActorParams {
    /// The markers and their noise.
    #[serde(default)]
    pub mocap: MocapParams,
}

impl Params for MocapActorParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.mocap.validate("mocap.")
    }
}

/// The motion capture; see the module docs.
pub struct Mocap {
    p: MocapActorParams,
    truth: Input<Points>,
    observation: Output<Points>,
}

impl Actor for Mocap {
    type Params = MocapActorParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Points>("truth", "the true points, m"),
        PortSpec::output::<Points>("observation", "the measured points, m"),
    ];

    fn build(p: MocapActorParams, ports: &mut Ports) -> Result<Self, BuildError> {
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
        let at = |p: [f64; 3]| Isometry3::translation(p[0], p[1], p[2]);
        let seen = observe(&[at(truth.mid), at(truth.ee)], &self.p.mocap, ctx.rng());
        self.observation.publish(Points {
            ee: seen.ee,
            mid: seen.mid,
            ..Default::default()
        })?;
        Ok(())
    }
}

/// Parameters of [`Babbler`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BabblerParams {
    /// The most a pressure changes per tick, kPa (the paper: ±20 % of the 0–350 kPa range).
    #[serde(default = "default_delta")]
    pub max_delta_kpa: f64,
}

fn default_delta() -> f64 {
    BABBLE_DELTA_KPA
}

impl Default for BabblerParams {
    fn default() -> Self {
        Self {
            max_delta_kpa: default_delta(),
        }
    }
}

impl Params for BabblerParams {
    fn validate(&self) -> Result<(), ParamError> {
        ParamError::positive("max_delta_kpa", self.max_delta_kpa)
    }
}

/// The babbler; see the module docs.
pub struct Babbler {
    p: BabblerParams,
    setup: Input<EpisodeSetup>,
    observation: Input<Points>,
    command: Output<Command>,
    samples: Output<BabbleSample>,
    tau: [f64; TAU_DIM],
    /// The data set being babbled and the samples sent for it.
    current: Option<(u64, u64)>,
    last_observation: u64,
}

impl Actor for Babbler {
    type Params = BabblerParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<EpisodeSetup>("setup", "the study's phase"),
        PortSpec::latest::<Points>("observation", "the measured points, m"),
        PortSpec::output::<Command>("command", "babbled pressures, kPa"),
        PortSpec::output::<BabbleSample>("samples", "each babbling step with its positions"),
    ];

    fn build(p: BabblerParams, ports: &mut Ports) -> Result<Self, BuildError> {
        Ok(Self {
            setup: ports.input("setup")?,
            observation: ports.input("observation")?,
            command: ports.output("command")?,
            samples: ports.output("samples")?,
            tau: [0.0; TAU_DIM],
            current: None,
            last_observation: 0,
            p,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let Some(setup) = self.setup.latest().copied() else {
            return Ok(());
        };
        if Phase::from_u64(setup.phase) != Some(Phase::Babble) {
            self.current = None;
            return Ok(());
        }
        let sent = match self.current {
            Some((episode, sent)) if episode == setup.episode => sent,
            _ => 0,
        };
        // Only positions measured since the data set began, each once.
        let seen = self.observation.latest().copied().filter(|o| {
            o.header.stamp_ns > setup.header.stamp_ns && o.header.stamp_ns > self.last_observation
        });
        let Some(seen) = seen else {
            if sent == 0 {
                self.tau = [0.0; TAU_DIM];
                self.command
                    .publish(Command::new(CommandMode::Effort, &self.tau))?;
            }
            self.current = Some((setup.episode, sent));
            return Ok(());
        };
        self.last_observation = seen.header.stamp_ns;
        if sent == 0 {
            // The data set's first sample is the arm at rest.
            self.tau = [0.0; TAU_DIM];
        } else {
            babble_step(&mut self.tau, ctx.rng(), self.p.max_delta_kpa);
        }
        self.command
            .publish(Command::new(CommandMode::Effort, &self.tau))?;
        self.samples.publish(BabbleSample {
            tau_kpa: self.tau,
            ee: seen.ee,
            mid: seen.mid,
            payload_g: setup.payload_g,
            dataset: u64::from(setup.dataset),
            ..Default::default()
        })?;
        self.current = Some((setup.episode, sent + 1));
        Ok(())
    }

    fn reset(&mut self, _ctx: &mut Context) {
        self.current = None;
        self.tau = [0.0; TAU_DIM];
    }
}
