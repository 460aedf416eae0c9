//! The paper's figures of the robot beside the plant's, measured through the dynamic plant.
//!
//! Steady-state figures (elongation, bending) are a module on its own, as the paper states
//! them: gravity off, the other module idle, 5 s of settling. The rest figures are the arm
//! hanging under its own weight. The task-space figures babble the plant exactly as the paper
//! babbled the robot (10 000 samples at 10 Hz, ±70 kPa, 0–350 kPa, [`babble_step`]) from a fixed
//! seed and take each axis's extent (max − min) of the end-effector.

use std::fmt;

use rand::SeedableRng;

use super::{MAX_KPA, Plant, PlantError, PlantParams, babble::BABBLE_DELTA_KPA, babble_step};

/// The seed of the calibration's babbling walk.
pub const CALIBRATION_SEED: u64 = 21;
/// Samples of the calibration's babbling walk (the paper's dataset size, §III-A).
pub const CALIBRATION_SAMPLES: usize = 10_000;
/// The babbling and sensing period, s (10 Hz, §III-A).
pub const SAMPLE_PERIOD_S: f64 = 0.1;
/// The paper's heaviest payload, kg (§III-A, §V-B).
pub const HEAVIEST_PAYLOAD_KG: f64 = 0.165;

/// One figure of the paper and the plant's value of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationFigure {
    /// What is measured.
    pub name: &'static str,
    /// The paper's value.
    pub paper: f64,
    /// The plant's value.
    pub ours: f64,
    /// Unit of both.
    pub unit: &'static str,
}

impl CalibrationFigure {
    /// Ours minus the paper's, in the figure's unit.
    pub fn residual(&self) -> f64 {
        self.ours - self.paper
    }
}

/// The figures as a table: name | paper | ours | residual | unit.
pub struct CalibrationTable<'a>(pub &'a [CalibrationFigure]);

impl fmt::Display for CalibrationTable<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "| figure | paper | ours | residual | unit |")?;
        writeln!(f, "|---|---:|---:|---:|---|")?;
        for c in self.0 {
            writeln!(
                f,
                "| {} | {:.1} | {:.1} | {:+.1} | {} |",
                c.name,
                c.paper,
                c.ours,
                c.residual(),
                c.unit
            )?;
        }
        Ok(())
    }
}

/// The end-effector's extent (max − min) along x, y, z over `samples` babbling steps from rest
/// with `payload_kg` at the tip, m.
pub fn babbled_extents(
    p: &PlantParams,
    payload_kg: f64,
    samples: usize,
    seed: u64,
) -> Result<[f64; 3], PlantError> {
    let mut plant = Plant::new(p, payload_kg)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut tau = [0.0; 6];
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for _ in 0..samples {
        babble_step(&mut tau, &mut rng, BABBLE_DELTA_KPA);
        plant.command(&tau)?;
        plant.advance(SAMPLE_PERIOD_S);
        let ee = plant.points().ee;
        for a in 0..3 {
            lo[a] = lo[a].min(ee[a]);
            hi[a] = hi[a].max(ee[a]);
        }
    }
    Ok(std::array::from_fn(|a| hi[a] - lo[a]))
}

/// The proximal module's shape after 5 s at `kpa`, gravity off (a module on its own).
fn steady_module(p: &PlantParams, kpa: [f64; 3]) -> Result<super::ModuleShape, PlantError> {
    let alone = PlantParams {
        gravity_m_s2: 0.0,
        ..p.clone()
    };
    let mut plant = Plant::new(&alone, 0.0)?;
    plant.command(&[kpa[0], kpa[1], kpa[2], 0.0, 0.0, 0.0])?;
    plant.advance(5.0);
    Ok(plant.shapes()[0])
}

/// Every calibration figure, paper beside ours.
pub fn calibration(p: &PlantParams) -> Result<Vec<CalibrationFigure>, PlantError> {
    let fig = |name, paper, ours, unit| CalibrationFigure {
        name,
        paper,
        ours,
        unit,
    };
    let rest = Plant::new(p, 0.0)?;
    let [prox, dist] = rest.shapes();
    let elongated = steady_module(p, [MAX_KPA; 3])?;
    let bent = steady_module(p, [MAX_KPA, 0.0, 0.0])?;
    let free = babbled_extents(p, 0.0, CALIBRATION_SAMPLES, CALIBRATION_SEED)?;
    let loaded = babbled_extents(
        p,
        HEAVIEST_PAYLOAD_KG,
        CALIBRATION_SAMPLES,
        CALIBRATION_SEED,
    )?;
    let shrink = |a: usize| 100.0 * (1.0 - loaded[a] / free[a]);
    Ok(vec![
        fig(
            "rest length, proximal (hanging)",
            220.0,
            1e3 * prox.length_m,
            "mm",
        ),
        fig(
            "rest length, distal (hanging)",
            220.0,
            1e3 * dist.length_m,
            "mm",
        ),
        fig(
            "elongation, 3 chambers at 400 kPa",
            47.0,
            100.0 * (elongated.length_m / p.rest_length_m - 1.0),
            "%",
        ),
        fig(
            "bending, 1 chamber at 400 kPa",
            137.0,
            bent.bend_rad.to_degrees(),
            "deg",
        ),
        fig("rest tip z", -420.0, 1e3 * rest.points().ee[2], "mm"),
        fig("babbled ee x extent, 0 g", 500.0, 1e3 * free[0], "mm"),
        fig("babbled ee y extent, 0 g", 500.0, 1e3 * free[1], "mm"),
        fig("babbled ee z extent, 0 g", 170.0, 1e3 * free[2], "mm"),
        fig("165 g shrink of the x range", 25.0, shrink(0), "%"),
        fig("165 g shrink of the y range", 25.0, shrink(1), "%"),
        fig("165 g shrink of the z range", 50.0, shrink(2), "%"),
    ])
}
