//! The realtime policy actor (`ground_robot.policy`, the scan rate): the proposed ConvNet →
//! LSTM ([`super::steering::SteeringPolicy`]) steers the car in lap tests.
//!
//! Each new scan of a lap test goes through the ConvNet's feature layer and one LSTM step
//! (no allocation on this path); the class with the largest logit and the speed the driver's
//! throttle habit gives that class (cruise, eased in turns) go to the car. A scan of the wrong length or with a range that is not a distance (NaN, infinite,
//! negative) is refused with the reason logged (at powers of two, not every tick), counted,
//! and the car is told to stop; the LSTM's state is left as it was, so one bad scan costs one
//! decision. The LSTM's state starts from zero at each episode.
//!
//! Policy files come through the runtime's hot swap: checked and built off the tick, swapped
//! in at a tick boundary (the new policy's LSTM starts from zero state); a file for other
//! networks or a malformed one is refused and counted, and the running policy stays.

use runtime_core::swap::{Acted, HotSwap, ModelSlot, SwapConfig, SwapEvent};
use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::driver::DriverParams;
use super::msgs::{Joystick, Phase, PolicyStatus, RunSetup, Scan, ranges};
use super::steering::{CLASSES, NetParams, PolicySpec, STRAIGHT, SteeringPolicy};
use super::world::lidar::LidarParams;
use crate::nn::Architecture;

/// Parameters of [`PolicyActor`].
#[derive(Clone, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PolicyParams {
    /// The networks (the trainer's, through a YAML anchor).
    #[serde(default)]
    pub net: NetParams,
    /// The scanner (the LIDAR's, through a YAML anchor): its beams and range.
    #[serde(default)]
    pub lidar: LidarParams,
    /// The driver (its anchor): the policy commands the speed the driver's throttle habit gives
    /// the chosen steering class (cruise, eased in turns); only the steering is learned.
    #[serde(default)]
    pub driver: DriverParams,
    /// How policy offers are gated; see [`SwapConfig`].
    #[serde(default)]
    pub swap: SwapConfig,
}

impl Params for PolicyParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.lidar
            .validate()
            .map_err(|e| ParamError::new("lidar", e.to_string()))?;
        self.net
            .check(self.lidar.beams)
            .map_err(|e| ParamError::new("net", e.to_string()))?;
        self.driver
            .validate()
            .map_err(|e| ParamError::new("driver", e.to_string()))?;
        self.swap.trust().map_err(|e| ParamError::new("swap", e))?;
        Ok(())
    }
}

/// The policy actor; see the module docs.
pub struct PolicyActor {
    scan: Input<Scan>,
    setup: Input<RunSetup>,
    command: Output<Joystick>,
    status: Output<PolicyStatus>,
    policy: HotSwap<SteeringPolicy>,
    driver: DriverParams,
    last_seq: u32,
    set_at: u64,
    decisions: u64,
    refused_scans: u64,
    out: [f64; 1],
}

impl PolicyActor {
    fn publish_status(&mut self, force: bool) -> Result<(), ActorError> {
        if self.policy.take_change() || force {
            self.status.publish(PolicyStatus {
                version: self.policy.version(0),
                refused: self.policy.refused(),
                decisions: self.decisions,
                refused_scans: self.refused_scans,
                ..Default::default()
            })?;
        }
        Ok(())
    }
}

impl Actor for PolicyActor {
    type Params = PolicyParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<Scan>("scan", "the LIDAR's scans"),
        PortSpec::latest::<RunSetup>("setup", "the episode: a lap test or not"),
        PortSpec::blob_input(
            "weights",
            runtime_core::transport::InputMode::Queue(8),
            "policy files from the trainer",
        ),
        PortSpec::output::<Joystick>("command", "the policy's joystick"),
        PortSpec::output::<PolicyStatus>("status", "the policy in use"),
        PortSpec::output::<SwapEvent>("swaps", "each swap and refusal of a policy"),
    ];

    fn build(p: PolicyParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let spec = PolicySpec {
            beams: p.lidar.beams,
            net: p.net.clone(),
        };
        let slots = vec![ModelSlot {
            name: spec.model(),
            architecture: spec.architecture(),
        }];
        let (beams, net, max_range) = (p.lidar.beams, p.net.clone(), p.lidar.max_range_m as f32);
        let policy = HotSwap::new(
            ports,
            "weights",
            Some("swaps"),
            slots,
            &p.swap,
            1,
            Box::new(move |_, bytes| {
                SteeringPolicy::from_file(bytes, beams, &net, max_range).map_err(|e| e.to_string())
            }),
        )?;
        Ok(Self {
            scan: ports.input("scan")?,
            setup: ports.input("setup")?,
            command: ports.output("command")?,
            status: ports.output("status")?,
            policy,
            driver: p.driver.clone(),
            last_seq: 0,
            set_at: 0,
            decisions: 0,
            refused_scans: 0,
            out: [0.0],
        })
    }

    fn start(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.policy.start(ctx)?;
        self.publish_status(true)
    }

    fn stop(&mut self, _ctx: &mut Context) {
        self.policy.stop();
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        self.policy.boundary(ctx)?;
        self.publish_status(false)?;
        let Some(setup) = self.setup.latest().copied() else {
            return Ok(());
        };
        if Phase::from_u64(setup.phase) != Some(Phase::Laps) {
            return Ok(());
        }
        let Some(scan) = self
            .scan
            .latest()
            .copied()
            .filter(|s| s.header.stamp_ns >= self.set_at && s.seq != self.last_seq)
        else {
            return Ok(());
        };
        self.last_seq = scan.seq;
        let mut refused = None;
        let acted = self.policy.act(ctx, 0, &mut self.out, |p, out| {
            match p.decide(ranges(&scan.ranges, scan.beams as usize)) {
                Ok(class) => out[0] = class as f64,
                Err(e) => {
                    refused = Some(e);
                    out[0] = STRAIGHT as f64;
                }
            }
        })?;
        if !matches!(acted, Acted::Fresh | Acted::RolledBack) {
            return Ok(());
        }
        self.decisions += 1;
        let (class, speed) = match refused {
            Some(e) => {
                self.refused_scans += 1;
                if self.refused_scans.is_power_of_two() {
                    tracing::warn!(
                        "ground robot policy: scan refused ({e}); stopping the car ({} refused)",
                        self.refused_scans
                    );
                }
                self.publish_status(true)?;
                (STRAIGHT, 0.0)
            }
            None => {
                let class = (self.out[0] as usize).min(CLASSES - 1);
                (class, self.driver.speed_of_class(class))
            }
        };
        self.command.publish(Joystick {
            class: class as u64,
            speed,
            ..Default::default()
        })?;
        if self.decisions.is_multiple_of(400) {
            self.publish_status(true)?;
        }
        Ok(())
    }

    fn reset(&mut self, ctx: &mut Context) {
        if let Some(p) = self.policy.model(0) {
            p.reset();
        }
        self.last_seq = 0;
        self.set_at = ctx.now().as_nanos();
        self.scan.clear();
    }
}
