//! The robot as actors: the car, its LIDAR and the human-like driver.
//!
//! - [`PlantActor`] (`ground_robot.plant`, 100 Hz): the car ([`super::world::car`]) on the
//!   episode's track under the newest joystick command — the driver's in demonstrations, the
//!   policy's in lap tests, a stop otherwise. A command that is not finite or names no class
//!   is refused and counted, and the car is told to stop. A collision stops the car for the
//!   rest of the episode. Publishes [`CarState`] with the laps counted.
//! - [`LidarActor`] (`ground_robot.lidar`, the scan rate): casts the scan
//!   ([`super::world::lidar`]) from the car's newest pose against the track's walls.
//! - [`DriverActor`] (`ground_robot.driver`, the scan rate): the demonstrator
//!   ([`super::driver`]); in demonstrations it drives, and each scan goes to the trainer with
//!   the class it commanded then ([`Demo`]).
//!
//! A reset (a new episode) rebuilds the track and draws the start and the noise from the
//! episode's seed, so a drive repeats bit for bit.

use runtime_core::{
    Actor, ActorError, BuildError, Context, Input, Output, ParamError, Params, PortSpec, Ports,
};
use serde::Deserialize;

use super::driver::{Driver, DriverParams, steer_of_class};
use super::msgs::{CarState, Demo, Joystick, Phase, RunSetup, Scan, to_ranges};
use super::steering::CLASSES;
use super::world::car::{Car, CarParams};
use super::world::lidar::{self, LidarParams, MAX_BEAMS};
use super::world::track::{LapCounter, Track};
use super::world::{Pose, Vector2};
use super::{Rng, gaussian, seeded};

/// How far a drive's start is drawn from the track's nominal start.
#[derive(Clone, Copy, Debug, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct StartSpread {
    /// Along the centreline past the start line, m (uniform).
    pub along_m: f64,
    /// Across it, m (σ).
    pub lateral_m: f64,
    /// In heading, rad (σ).
    pub heading_rad: f64,
}

impl Default for StartSpread {
    fn default() -> Self {
        Self {
            along_m: 2.0,
            lateral_m: 0.05,
            heading_rad: 0.05,
        }
    }
}

/// The episode's start on `track` from `seed`.
pub fn start_pose(track: &Track, spread: &StartSpread, seed: u64) -> Pose {
    let mut rng = seeded(seed ^ 0x5eed_57a7);
    let u = rand::RngExt::random::<f64>(&mut rng);
    // Forward of the start line only: it lies on a straight, just past a corner.
    let s = u * spread.along_m;
    track.pose_at(
        s.rem_euclid(track.length()),
        spread.lateral_m * gaussian(&mut rng),
        spread.heading_rad * gaussian(&mut rng),
    )
}

/// The track of a setup, or the first where the setup names none that exists.
fn track_of(setup: Option<&RunSetup>) -> Track {
    let id = setup.map_or(0, |s| s.track as usize);
    Track::new(id)
        .or_else(|_| Track::new(0))
        .expect("track 0 is built in")
}

/// Parameters of [`PlantActor`].
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// The car (share it with the driver's through a YAML anchor).
    #[serde(default)]
    pub car: CarParams,
    /// Where drives start.
    #[serde(default)]
    pub start: StartSpread,
}

impl Params for PlantParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.car
            .validate()
            .map_err(|e| ParamError::new("car", e.to_string()))?;
        for (f, v) in [
            ("start.along_m", self.start.along_m),
            ("start.lateral_m", self.start.lateral_m),
            ("start.heading_rad", self.start.heading_rad),
        ] {
            ParamError::non_negative(f, v)?;
        }
        Ok(())
    }
}

/// The simulated car; see the module docs.
pub struct PlantActor {
    setup: Input<RunSetup>,
    driver: Input<Joystick>,
    policy: Input<Joystick>,
    state: Output<CarState>,
    p: PlantParams,
    track: Track,
    car: Car,
    laps: LapCounter,
    driven: f64,
    collided: bool,
    refused: u64,
    set_at: u64,
}

impl Actor for PlantActor {
    type Params = PlantParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<RunSetup>("setup", "the episode").optional(),
        PortSpec::latest::<Joystick>("driver", "the driver's commands").optional(),
        PortSpec::latest::<Joystick>("policy", "the policy's commands").optional(),
        PortSpec::output::<CarState>("state", "the car"),
    ];

    fn build(p: PlantParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let track = track_of(None);
        let car = Car::new(track.start());
        let laps = LapCounter::new(&track);
        Ok(Self {
            setup: ports.input("setup")?,
            driver: ports.input("driver")?,
            policy: ports.input("policy")?,
            state: ports.output("state")?,
            p,
            track,
            car,
            laps,
            driven: 0.0,
            collided: false,
            refused: 0,
            set_at: 0,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let phase = self.setup.latest().and_then(|s| Phase::from_u64(s.phase));
        let source = match phase {
            Some(Phase::Drive) => Some(&mut self.driver),
            Some(Phase::Laps) => Some(&mut self.policy),
            _ => None,
        };
        let set_at = self.set_at;
        let cmd = source.and_then(|s| s.latest().copied().filter(|c| c.header.stamp_ns >= set_at));
        let (steer, speed) = match cmd {
            Some(c) if (c.class as usize) < CLASSES && c.speed.is_finite() && c.speed >= 0.0 => (
                steer_of_class(c.class as usize, self.p.car.max_steer()),
                c.speed,
            ),
            Some(_) => {
                self.refused += 1;
                if self.refused.is_power_of_two() {
                    tracing::warn!(
                        "ground robot plant: refused {} bad joystick commands",
                        self.refused
                    );
                }
                (0.0, 0.0)
            }
            None => (0.0, 0.0),
        };
        let dt = ctx.period().map_or(0.01, |d| d.as_secs_f64());
        if !self.collided {
            let before = Vector2::new(self.car.pose.x, self.car.pose.y);
            self.car.step(&self.p.car, steer, speed, dt);
            let after = Vector2::new(self.car.pose.x, self.car.pose.y);
            self.driven += (after - before).norm();
            self.laps.update(&self.track, after);
            if self.car.collides(&self.p.car, self.track.walls()) {
                self.collided = true;
                self.car.speed = 0.0;
            }
        }
        let c = &self.car;
        self.state.publish(CarState {
            pose: [c.pose.x, c.pose.y, c.pose.heading],
            speed: c.speed,
            steer: c.steer,
            driven_m: self.driven,
            progress_m: self.track.progress(Vector2::new(c.pose.x, c.pose.y)),
            laps: u64::from(self.laps.laps()),
            collided: u64::from(self.collided),
            track: self.track.id() as u64,
            refused: self.refused,
            ..Default::default()
        })?;
        Ok(())
    }

    fn reset(&mut self, ctx: &mut Context) {
        let setup = self.setup.latest().copied();
        self.track = track_of(setup.as_ref());
        let pose = setup.map_or(self.track.start(), |s| {
            start_pose(&self.track, &self.p.start, s.seed)
        });
        self.car = Car::new(pose);
        self.laps = LapCounter::new(&self.track);
        self.laps.update(&self.track, Vector2::new(pose.x, pose.y));
        self.driven = 0.0;
        self.collided = false;
        self.set_at = ctx.now().as_nanos();
        self.driver.clear();
        self.policy.clear();
    }
}

/// The car of a state message.
pub fn car_of(s: &CarState) -> Car {
    let mut car = Car::new(Pose {
        x: s.pose[0],
        y: s.pose[1],
        heading: s.pose[2],
    });
    car.speed = s.speed;
    car.steer = s.steer;
    car
}

/// Parameters of [`LidarActor`].
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LidarActorParams {
    /// The scanner.
    #[serde(default)]
    pub lidar: LidarParams,
    /// The car it is mounted on, over the front axle (the plant's, through a YAML anchor).
    #[serde(default)]
    pub car: CarParams,
}

impl Params for LidarActorParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.lidar
            .validate()
            .map_err(|e| ParamError::new("lidar", e.to_string()))?;
        self.car
            .validate()
            .map_err(|e| ParamError::new("car", e.to_string()))
    }
}

/// The scanner; see the module docs.
pub struct LidarActor {
    setup: Input<RunSetup>,
    state: Input<CarState>,
    scan: Output<Scan>,
    p: LidarParams,
    car: CarParams,
    track: Track,
    rng: Rng,
    ranges: Vec<f32>,
    seq: u32,
    set_at: u64,
}

impl Actor for LidarActor {
    type Params = LidarActorParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<RunSetup>("setup", "the episode").optional(),
        PortSpec::latest::<CarState>("state", "the car's pose"),
        PortSpec::output::<Scan>("scan", "the scan"),
    ];

    fn build(p: LidarActorParams, ports: &mut Ports) -> Result<Self, BuildError> {
        if p.lidar.beams > MAX_BEAMS {
            return Err(BuildError::Invalid(format!(
                "{} beams, a scan message holds {MAX_BEAMS}",
                p.lidar.beams
            )));
        }
        Ok(Self {
            setup: ports.input("setup")?,
            state: ports.input("state")?,
            scan: ports.output("scan")?,
            ranges: vec![0.0; p.lidar.beams],
            p: p.lidar,
            car: p.car,
            track: track_of(None),
            rng: seeded(0),
            seq: 0,
            set_at: 0,
        })
    }

    fn tick(&mut self, _ctx: &mut Context) -> Result<(), ActorError> {
        let Some(s) = self
            .state
            .latest()
            .copied()
            .filter(|s| s.header.stamp_ns >= self.set_at)
        else {
            return Ok(());
        };
        let pose = car_of(&s).lidar_pose(&self.car);
        lidar::scan(
            &self.p,
            self.track.walls(),
            pose,
            &mut self.rng,
            &mut self.ranges,
        )
        .map_err(|e| ActorError::failed(format!("ground robot lidar: {e}")))?;
        self.seq += 1;
        self.scan.publish(Scan {
            beams: self.ranges.len() as u32,
            seq: self.seq,
            fov: self.p.fov_deg.to_radians() as f32,
            max_range: self.p.max_range_m as f32,
            ranges: to_ranges(&self.ranges),
            ..Default::default()
        })?;
        Ok(())
    }

    fn reset(&mut self, ctx: &mut Context) {
        let setup = self.setup.latest().copied();
        self.track = track_of(setup.as_ref());
        self.rng = seeded(setup.map_or(0, |s| s.seed) ^ 0x11da_0000);
        self.seq = 0;
        self.set_at = ctx.now().as_nanos();
        self.state.clear();
    }
}

/// Parameters of [`DriverActor`].
#[derive(Clone, Debug, Default, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DriverActorParams {
    /// The driver.
    #[serde(default)]
    pub driver: DriverParams,
    /// The car it drives (the plant's, through a YAML anchor).
    #[serde(default)]
    pub car: CarParams,
}

impl Params for DriverActorParams {
    fn validate(&self) -> Result<(), ParamError> {
        self.driver
            .validate()
            .map_err(|e| ParamError::new("driver", e.to_string()))?;
        self.car
            .validate()
            .map_err(|e| ParamError::new("car", e.to_string()))
    }
}

/// The demonstrator; see the module docs.
pub struct DriverActor {
    setup: Input<RunSetup>,
    state: Input<CarState>,
    scan: Input<Scan>,
    command: Output<Joystick>,
    demos: Output<Demo>,
    p: DriverActorParams,
    driver: Driver,
    track: Track,
    last_seq: u32,
    set_at: u64,
}

impl Actor for DriverActor {
    type Params = DriverActorParams;
    const PORTS: &'static [PortSpec] = &[
        PortSpec::latest::<RunSetup>("setup", "the episode"),
        PortSpec::latest::<CarState>("state", "the car, as the driver sees it"),
        PortSpec::latest::<Scan>("scan", "the scan recorded with each command"),
        PortSpec::output::<Joystick>("command", "the driver's joystick"),
        PortSpec::output::<Demo>("demos", "scans with the commanded class, to the trainer"),
    ];

    fn build(p: DriverActorParams, ports: &mut Ports) -> Result<Self, BuildError> {
        let driver =
            Driver::new(&p.driver, &p.car, 0).map_err(|e| BuildError::Invalid(e.to_string()))?;
        Ok(Self {
            setup: ports.input("setup")?,
            state: ports.input("state")?,
            scan: ports.input("scan")?,
            command: ports.output("command")?,
            demos: ports.output("demos")?,
            driver,
            track: track_of(None),
            p,
            last_seq: 0,
            set_at: 0,
        })
    }

    fn tick(&mut self, ctx: &mut Context) -> Result<(), ActorError> {
        let Some(setup) = self.setup.latest().copied() else {
            return Ok(());
        };
        if Phase::from_u64(setup.phase) != Some(Phase::Drive) {
            return Ok(());
        }
        let Some(s) = self
            .state
            .latest()
            .copied()
            .filter(|s| s.header.stamp_ns >= self.set_at)
        else {
            return Ok(());
        };
        let t = ctx
            .now()
            .since(runtime_core::Time(self.set_at))
            .as_secs_f64();
        let js = self.driver.command(t, &car_of(&s), &self.track);
        self.command.publish(Joystick {
            class: js.class as u64,
            speed: js.speed_mps,
            ..Default::default()
        })?;
        if let Some(scan) = self
            .scan
            .latest()
            .copied()
            .filter(|c| c.header.stamp_ns >= self.set_at && c.seq != self.last_seq)
        {
            self.last_seq = scan.seq;
            self.demos.publish(Demo {
                track: setup.track as u32,
                run: setup.run as u32,
                class: js.class as u32,
                beams: scan.beams,
                max_range: scan.max_range,
                seq: scan.seq,
                ranges: scan.ranges,
                ..Default::default()
            })?;
        }
        Ok(())
    }

    fn reset(&mut self, ctx: &mut Context) {
        let setup = self.setup.latest().copied();
        self.track = track_of(setup.as_ref());
        let seed = setup.map_or(0, |s| s.seed) ^ 0xd71e_0000;
        if let Ok(d) = Driver::new(&self.p.driver, &self.p.car, seed) {
            self.driver = d;
        }
        self.last_seq = 0;
        self.set_at = ctx.now().as_nanos();
        self.state.clear();
        self.scan.clear();
    }
}
