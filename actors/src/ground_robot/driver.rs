//! The human supervisor whose joystick demonstrations the policies learn from.
//!
//! The driver sees the maze and the car's true pose (not the scan) and steers with an
//! 11-level joystick: the level is the class the policies predict, [`STRAIGHT`] in the
//! middle, full lock either side at the ends. Three things make it drive like a person, and
//! all three make its command depend on what it saw before, not only on what the LIDAR sees
//! now; that history is what the paper's LSTM can exploit and a per-scan classifier cannot:
//!
//! 1. **Reaction delay.** It acts on the pose it saw `reaction_s` ago (a quarter second is a
//!    person's simple reaction time), so its command now answers the scan of several ticks
//!    back.
//! 2. **Discrete levels with hysteresis.** It holds a joystick level until the steer it
//!    wants is `hysteresis_levels` levels away from it (more than half a level: a clear move
//!    past the midpoint toward the neighbouring level), so in the same place it may be
//!    holding either of two levels depending on where it came from.
//! 3. **Commitment at forks.** When a fork comes within `junction_sight_m` it picks a branch
//!    (a seeded coin per pass) and holds it until the merge. Between the split and the
//!    island's nose both branches are open in the scan; only the earlier decision says which
//!    way the car turns.
//!
//! It follows its lane (the centreline, or the chosen branch's lane inside a fork) by pure
//! pursuit of the lane point `lookahead_m` ahead in arc length, at the cruise speed less a
//! slowdown proportional to the joystick's deflection (it eases off in sharp turns).

use std::collections::VecDeque;

use rand::RngExt;

use super::world::car::{Car, CarError, CarParams};
use super::world::track::{LEFT, RIGHT, Track};
use super::world::{Pose, Vector2};
use super::{Rng, seeded};

#[cfg(test)]
mod tests;

/// Joystick steering levels: the classes.
pub const LEVELS: usize = 11;
/// The level that steers straight.
pub const STRAIGHT: usize = 5;

/// The wheel angle (rad) level `class` asks for: `(class − 5)/5 · max_steer` (levels past the
/// last read as the last).
pub fn steer_of_class(class: usize, max_steer_rad: f64) -> f64 {
    let class = class.min(LEVELS - 1) as f64;
    (class - STRAIGHT as f64) / STRAIGHT as f64 * max_steer_rad
}

/// The level nearest wheel angle `steer_rad` (a non-finite angle reads as straight).
pub fn class_of_steer(steer_rad: f64, max_steer_rad: f64) -> usize {
    let x = STRAIGHT as f64 + steer_rad / max_steer_rad * STRAIGHT as f64;
    if x.is_finite() {
        x.round().clamp(0.0, (LEVELS - 1) as f64) as usize
    } else {
        STRAIGHT
    }
}

/// Why driver parameters were refused.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum DriverError {
    /// A speed or distance that must be positive is not (or is not finite).
    #[error("{field} must be positive and finite, got {value}")]
    NotPositive {
        /// The [`DriverParams`] field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A delay or distance that must be non-negative is not (or is not finite).
    #[error("{field} must be non-negative and finite, got {value}")]
    Negative {
        /// The [`DriverParams`] field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A value outside its range.
    #[error("{field} must be in [{min}, {max}), got {value}")]
    OutOfRange {
        /// The [`DriverParams`] field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The smallest allowed.
        min: f64,
        /// The bound above.
        max: f64,
    },
    /// A cruise speed the car cannot reach.
    #[error("cruise_mps {cruise} is above the car's max_speed_mps {max}")]
    CruiseTooFast {
        /// The cruise speed asked for.
        cruise: f64,
        /// The car's limit.
        max: f64,
    },
    /// The car's parameters were refused.
    #[error(transparent)]
    Car(#[from] CarError),
}

/// How the driver reacts, aims and chooses.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DriverParams {
    /// How old the view is that the driver acts on, s.
    pub reaction_s: f64,
    /// Speed on straights, m/s.
    pub cruise_mps: f64,
    /// How far ahead along the lane the driver aims, m.
    pub lookahead_m: f64,
    /// How many levels the wanted steer must be from the held level to move the stick
    /// (0.5: plain rounding, no hysteresis).
    pub hysteresis_levels: f64,
    /// How far before a fork's split the driver decides on a branch, m.
    pub junction_sight_m: f64,
    /// The fraction of the cruise speed given up at full lock.
    pub turn_slowdown: f64,
}

impl Default for DriverParams {
    fn default() -> Self {
        Self {
            // A person's simple reaction time.
            reaction_s: 0.25,
            // Walking pace: a 1.4 m corridor leaves no room for more with a quarter second's
            // delay.
            cruise_mps: 1.0,
            // About three wheelbases: smooth on the straights, tight enough for the corners.
            lookahead_m: 1.0,
            // Three quarters of a level: holds the stick through small wobbles.
            hysteresis_levels: 0.75,
            // The island's nose is in plain view from three metres.
            junction_sight_m: 3.0,
            // Eases to 60 % of cruise at full lock.
            turn_slowdown: 0.4,
        }
    }
}

impl DriverParams {
    /// The speed that goes with a steering class: the cruise speed, eased by `turn_slowdown`
    /// toward full lock (the driver's throttle habit, which the learned policy keeps).
    pub fn speed_of_class(&self, class: usize) -> f64 {
        let deflection = (class as f64 - STRAIGHT as f64).abs() / STRAIGHT as f64;
        self.cruise_mps * (1.0 - self.turn_slowdown * deflection.min(1.0))
    }

    /// Every value finite and within its range.
    pub fn validate(&self) -> Result<(), DriverError> {
        for (field, value) in [
            ("reaction_s", self.reaction_s),
            ("junction_sight_m", self.junction_sight_m),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(DriverError::Negative { field, value });
            }
        }
        for (field, value) in [
            ("cruise_mps", self.cruise_mps),
            ("lookahead_m", self.lookahead_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(DriverError::NotPositive { field, value });
            }
        }
        for (field, value, min, max) in [
            ("hysteresis_levels", self.hysteresis_levels, 0.5, 3.0),
            ("turn_slowdown", self.turn_slowdown, 0.0, 1.0),
        ] {
            if !(min..max).contains(&value) {
                return Err(DriverError::OutOfRange {
                    field,
                    value,
                    min,
                    max,
                });
            }
        }
        Ok(())
    }
}

/// What the driver does with the joystick: a steering level and a speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Joystick {
    /// The steering level, `0..LEVELS`.
    pub class: usize,
    /// The speed asked for, m/s.
    pub speed_mps: f64,
}

/// The demonstrating driver: its memory of what it saw, the stick it holds, the branch it
/// chose.
#[derive(Clone, Debug)]
pub struct Driver {
    params: DriverParams,
    car: CarParams,
    rng: Rng,
    /// What it saw and when, oldest first; the front is the view it acts on.
    seen: VecDeque<(f64, Pose)>,
    class: usize,
    /// The fork and branch it is committed to.
    committed: Option<(usize, usize)>,
}

impl Driver {
    /// A driver for a car with `car`'s limits, choosing branches from `seed`.
    pub fn new(params: &DriverParams, car: &CarParams, seed: u64) -> Result<Driver, DriverError> {
        params.validate()?;
        car.validate()?;
        if params.cruise_mps > car.max_speed_mps {
            return Err(DriverError::CruiseTooFast {
                cruise: params.cruise_mps,
                max: car.max_speed_mps,
            });
        }
        Ok(Driver {
            params: params.clone(),
            car: *car,
            rng: seeded(seed),
            seen: VecDeque::new(),
            class: STRAIGHT,
            committed: None,
        })
    }

    /// Forgets what it saw and chose (a new episode); the branch choices go on from the
    /// same random stream.
    pub fn reset(&mut self) {
        self.seen.clear();
        self.class = STRAIGHT;
        self.committed = None;
    }

    /// The joystick at time `t_s` (s, called at the scan rate), having seen `car` now.
    pub fn command(&mut self, t_s: f64, car: &Car, track: &Track) -> Joystick {
        let view = self.look(t_s, car.pose);
        let (s, lateral) = track.locate(view.position());
        self.commit(track, s, lateral);
        let wanted = self.pursue(track, &view, s);
        let max = self.car.max_steer();
        let x = (STRAIGHT as f64 + wanted / max * STRAIGHT as f64).clamp(0.0, (LEVELS - 1) as f64);
        if x.is_finite() && (x - self.class as f64).abs() >= self.params.hysteresis_levels {
            self.class = x.round() as usize;
        }
        Joystick {
            class: self.class,
            speed_mps: self.params.speed_of_class(self.class),
        }
    }

    /// The branch ([`LEFT`] or [`RIGHT`]) it is committed to, while at a fork.
    pub fn branch(&self) -> Option<usize> {
        self.committed.map(|(_, b)| b)
    }

    /// The fork (an index into [`Track::forks`]) it is committed at.
    pub fn fork(&self) -> Option<usize> {
        self.committed.map(|(f, _)| f)
    }

    /// The level it holds.
    pub fn class(&self) -> usize {
        self.class
    }

    /// Remembers `pose` seen at `t_s` and returns the view `reaction_s` old (the oldest it has
    /// early on). Time running backwards starts the memory afresh; a non-finite time is not
    /// remembered.
    fn look(&mut self, t_s: f64, pose: Pose) -> Pose {
        if !t_s.is_finite() {
            return self.seen.front().map_or(pose, |v| v.1);
        }
        if self.seen.back().is_some_and(|v| v.0 > t_s) {
            self.seen.clear();
        }
        self.seen.push_back((t_s, pose));
        let cutoff = t_s - self.params.reaction_s;
        while self.seen.len() > 1 && self.seen[1].0 <= cutoff {
            self.seen.pop_front();
        }
        self.seen.front().map_or(pose, |v| v.1)
    }

    /// Keeps, drops or makes the commitment to a fork's branch for a view at arc length `s`,
    /// `lateral` off the centreline.
    fn commit(&mut self, track: &Track, s: f64, lateral: f64) {
        let length = track.length();
        let sight = self.params.junction_sight_m.max(self.params.lookahead_m);
        let near = |i: usize| {
            let f = &track.forks()[i];
            f.contains(s) || (f.split_s - s).rem_euclid(length) <= sight
        };
        if self.committed.is_some_and(|(f, _)| !near(f)) {
            self.committed = None;
        }
        if self.committed.is_some() {
            return;
        }
        if let Some(i) = (0..track.forks().len()).find(|&i| near(i)) {
            let f = &track.forks()[i];
            // Already beside the island (a start inside the fork): the branch it is in.
            let branch = if f.contains(s) && lateral.abs() > f.offset_m / 4.0 {
                if lateral > 0.0 { LEFT } else { RIGHT }
            } else if self.rng.random::<f64>() < 0.5 {
                LEFT
            } else {
                RIGHT
            };
            self.committed = Some((i, branch));
        }
    }

    /// The wheel angle that puts the rear axle on an arc through the lane point `lookahead_m`
    /// ahead of arc length `s`.
    fn pursue(&self, track: &Track, view: &Pose, s: f64) -> f64 {
        let aim_s = (s + self.params.lookahead_m).rem_euclid(track.length());
        let (c, t) = track.centreline(aim_s);
        let offset = self
            .committed
            .map_or(0.0, |(f, b)| track.forks()[f].offset(aim_s, b));
        let aim = c + Vector2::new(-t.y, t.x) * offset;
        let d = aim - view.position();
        let (sin, cos) = view.heading.sin_cos();
        let ahead = Vector2::new(cos * d.x + sin * d.y, -sin * d.x + cos * d.y);
        let distance = ahead.norm().max(1e-6);
        let alpha = ahead.y.atan2(ahead.x);
        (2.0 * self.car.wheelbase_m * alpha.sin() / distance).atan()
    }
}
