//! Motor-babbling recordings and the windows the forward models learn from.
//!
//! A [`Sample`] `k` is what the 10 Hz loop sees at tick `k`: the motion capture's end-effector
//! and mid-section points `x_k` (measured first), then the six pressures `τ_k` it commands
//! until the next tick. A window with history `T` ending at step `t` holds the steps
//! `t − T ..= t` and its target is `x_{t+1}`, the paper's eqs. 2 and 3 (which write the inputs as
//! `τ_t, …, τ_{t−T}` and `x_t, …, x_{t−T}`).
//!
//! **Split** (the paper's 75 / 10 / 15 %): each recording is cut in time into contiguous
//! blocks, train first, then validation, then test, and a window belongs to a block only if all
//! its steps and its target lie inside it. Shuffled windows would put near-copies of every test
//! window (its neighbours one tick away) in the training set; blocks keep the test honest.
//! Ours: the paper does not say how it split.

use std::ops::Range;

use super::mocap::{MocapParams, observe};
use super::plant::babble::BABBLE_DELTA_KPA;
use super::plant::{Plant, PlantError, PlantParams, babble_step};

/// Values of a position vector `x`: the end-effector, then the mid-section (m).
pub const X_DIM: usize = 6;
/// Pressure inputs: proximal chambers 1–3, then distal 1–3 (kPa).
pub const TAU_DIM: usize = 6;

/// `x = [ee, mid]`: the layout every window, model and state uses.
pub fn stack(ee: &[f64; 3], mid: &[f64; 3]) -> [f64; X_DIM] {
    [ee[0], ee[1], ee[2], mid[0], mid[1], mid[2]]
}

/// One tick of a recording.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// The pressures commanded at this tick, kPa.
    pub tau_kpa: [f64; TAU_DIM],
    /// The end-effector point, m.
    pub ee: [f64; 3],
    /// The mid-section point, m.
    pub mid: [f64; 3],
}

impl Sample {
    /// `x = [ee, mid]`.
    pub fn x(&self) -> [f64; X_DIM] {
        stack(&self.ee, &self.mid)
    }

    /// Every value finite.
    pub fn is_finite(&self) -> bool {
        self.tau_kpa
            .iter()
            .chain(&self.ee)
            .chain(&self.mid)
            .all(|v| v.is_finite())
    }
}

/// One babbling session at one payload.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recording {
    /// The payload at the tip, g.
    pub payload_g: f64,
    /// The ticks, in order.
    pub samples: Vec<Sample>,
}

/// A block of a recording.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// Fitted on.
    Train,
    /// Early stopping and the learning-rate schedule look at it.
    Validation,
    /// Scored once, for the tables.
    Test,
}

/// How a recording is cut: the training and validation fractions; the test block is the rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Split {
    /// Fraction for training (the paper: 0.75).
    pub train: f64,
    /// Fraction for validation (the paper: 0.10).
    pub validation: f64,
}

impl Default for Split {
    fn default() -> Self {
        Self {
            train: 0.75,
            validation: 0.10,
        }
    }
}

impl Recording {
    /// The sample indices of `part`.
    pub fn part(&self, part: Part, split: Split) -> Range<usize> {
        let n = self.samples.len();
        let a = ((n as f64) * split.train).round() as usize;
        let b = ((n as f64) * (split.train + split.validation)).round() as usize;
        let (a, b) = (a.min(n), b.clamp(a.min(n), n));
        match part {
            Part::Train => 0..a,
            Part::Validation => a..b,
            Part::Test => b..n,
        }
    }

    /// The last step `t` of every window with history `history` inside `part`: steps
    /// `t − history ..= t` and the target `t + 1` all in the block, all of them finite.
    pub fn windows(&self, part: Part, split: Split, history: usize) -> Vec<usize> {
        let r = self.part(part, split);
        if r.len() < history + 2 {
            return Vec::new();
        }
        (r.start + history..r.end - 1)
            .filter(|&t| {
                self.samples[t - history..=t + 1]
                    .iter()
                    .all(Sample::is_finite)
            })
            .collect()
    }
}

/// A babbling session on the plant, as the babbler, the plant and the motion capture actors
/// run it at 10 Hz: from rest, each tick measures the points, then takes one babbling step of
/// the pressures ([`babble_step`], ±20 % of the range) and holds it for `period_s`.
pub fn babble(
    plant: &PlantParams,
    mocap: &MocapParams,
    payload_g: f64,
    samples: usize,
    period_s: f64,
    rng: &mut impl rand::Rng,
) -> Result<Recording, PlantError> {
    let mut arm = Plant::new(plant, payload_g * 1e-3)?;
    let mut tau = [0.0; TAU_DIM];
    let mut rec = Recording {
        payload_g,
        samples: Vec::with_capacity(samples),
    };
    for k in 0..samples {
        let seen = observe(&arm.sections(), mocap, rng);
        if k > 0 {
            babble_step(&mut tau, rng, BABBLE_DELTA_KPA);
        }
        arm.command(&tau)?;
        rec.samples.push(Sample {
            tau_kpa: tau,
            ee: seen.ee,
            mid: seen.mid,
        });
        arm.advance(period_s);
    }
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_stay_inside_their_block_and_blocks_do_not_overlap() {
        let mut rec = Recording {
            payload_g: 0.0,
            samples: vec![Sample::default(); 100],
        };
        rec.samples[50].ee[0] = f64::NAN;
        let split = Split::default();
        assert_eq!(rec.part(Part::Train, split), 0..75);
        assert_eq!(rec.part(Part::Validation, split), 75..85);
        assert_eq!(rec.part(Part::Test, split), 85..100);
        let train = rec.windows(Part::Train, split, 3);
        // t = 3 ..= 73 (target 74), without the windows touching the NaN at 50.
        assert_eq!(train.first(), Some(&3));
        assert_eq!(train.last(), Some(&73));
        assert!(train.iter().all(|t| !(49..=53).contains(t)));
        assert_eq!(train.len(), 71 - 5);
        assert_eq!(
            rec.windows(Part::Validation, split, 3),
            (78..84).collect::<Vec<_>>()
        );
        assert!(rec.windows(Part::Validation, split, 9).is_empty());
    }
}
