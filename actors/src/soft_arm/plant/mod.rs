//! The AM-I-Support arm as a physics plant: six pressure set-points in, two body points out.
//!
//! The paper characterises the robot only by steady-state extremes (47 % elongation, 137°
//! bending, §II-A), its babbled task space (50 × 50 × 17 cm, Fig. 2) and the payload's shrink of
//! it (§V-B), and says the extremes are "hardly reachable" dynamically because of the material
//! and the valves. Its forward-model study (Table I: a history of one sample fails, three are
//! best) implies the next position depends on at least two past samples at 10 Hz. The plant is
//! the simplest chain that has all of these, each stage a place a learned model must look into:
//!
//! 1. **Valves** (one per chamber): dead time, then a first-order lag with a slew limit from the
//!    set-point to the chamber pressure.
//! 2. **Chamber strain** `ε(p) = ε_max (p/400 kPa)ⁿ`: convex, so that 0–350 kPa stretches far
//!    less than the 47 % at 400 kPa.
//! 3. **Constant curvature** ([`kinematics`]): the three strains of a module give its *free*
//!    configuration `q* = [ℓ, b_x, b_y]` (length and bending vector, Webster–Jones).
//! 4. **Material**: each of the six configuration coordinates is a standard linear solid
//!    (equilibrium spring ‖ Maxwell arm) with light modal inertia and damping, driven by the
//!    pneumatic force `k∞ (q* − q₀)` and by gravity. A step creeps: the fast share
//!    `1/(1 + k₁/k∞)` after the valve, the rest with the Maxwell time.
//! 5. **Gravity**: the generalised force `−∂V/∂q` of `V = g (m z_prox + m z_dist + m_load z_tip)`
//!    (module weights at their arcs' centroids, the payload at the tip), by central differences.
//!    Hanging down, gravity always pulls towards the vertical, so it shrinks the reach and
//!    stretches the modules; the stiffnesses set by how much.
//!
//! **Frame**: z up, the arm hanging to negative z; the proximal base plate is at
//! `(0, 0, base_plate_z_m)` and the origin below it (see [`PlantParams::base_plate_z_m`] for
//! why). Seen from above, chambers 1, 2, 3 of both modules lie at azimuths 0°, 120°, 240° (chamber
//! 1 on +x); a chamber's pressure bends its module away from it (chamber 1 moves the tip to −x).
//! The distal module is bolted to the proximal one without twist.
//!
//! One 0.1 s [`Plant::advance`] is 50 sub-steps of fourteen module evaluations each (twelve
//! for the gravity's central differences): about 0.1 ms, so a study's tens of thousands of
//! babbling samples take seconds.

pub mod babble;
pub mod calibration;
pub mod kinematics;
pub mod params;
#[cfg(test)]
mod tests;

use std::collections::VecDeque;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use runtime_core::ParamError;

pub use babble::babble_step;
pub use calibration::{CalibrationFigure, CalibrationTable, calibration};
pub use params::PlantParams;

/// The material limit of a chamber's pressure, kPa (§II-A).
pub const MAX_KPA: f64 = 400.0;
/// The highest pressure the paper's babbling and controller use, kPa (§IV-A).
pub const USED_KPA: f64 = 350.0;
/// The heaviest payload the plant accepts, kg (three times the paper's heaviest, 165 g).
pub const MAX_PAYLOAD_KG: f64 = 0.5;

/// The tracked points, in the plant's frame, m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Points {
    /// The end-effector: the centre of the distal module's tip.
    pub ee: [f64; 3],
    /// The mid-section: the centre of the joint between the proximal and the distal module.
    pub mid: [f64; 3],
}

/// One module's shape now.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModuleShape {
    /// Length along the axis, m.
    pub length_m: f64,
    /// Bending angle θ = κℓ of the end w.r.t. the module's base normal, rad.
    pub bend_rad: f64,
}

/// Why the plant refused a request.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// The parameters cannot describe a robot.
    #[error(transparent)]
    Params(#[from] ParamError),
    /// A payload that is negative, too heavy or not a number.
    #[error("payload {kg} kg: expected a finite mass in 0..={MAX_PAYLOAD_KG} kg")]
    Payload {
        /// The refused mass, kg.
        kg: f64,
    },
    /// A pressure set-point outside the chambers' range or not a number.
    #[error(
        "{} chamber {}: {kpa} kPa, expected a finite pressure in 0..={MAX_KPA} kPa",
        if *chamber < 3 { "proximal" } else { "distal" },
        chamber % 3 + 1
    )]
    Pressure {
        /// Index of the chamber, 0–2 proximal 1–3, 3–5 distal 1–3.
        chamber: usize,
        /// The refused set-point, kPa.
        kpa: f64,
    },
}

/// The simulated robot: valves, material and gravity, integrated in fixed sub-steps.
#[derive(Clone, Debug)]
pub struct Plant {
    p: PlantParams,
    payload_kg: f64,
    /// The last accepted set-points, kPa.
    commanded: [f64; 6],
    /// Set-points on their way through the valves' dead time: (sub-step due, kPa).
    in_flight: VecDeque<(u64, [f64; 6])>,
    /// The set-points the valves follow now, kPa.
    setpoint: [f64; 6],
    /// Chamber pressures, kPa.
    pressure: [f64; 6],
    /// Configuration `[ℓ, b_x, b_y]` of the proximal then the distal module.
    q: [f64; 6],
    /// Its rate.
    velocity: [f64; 6],
    /// The Maxwell arms' forces.
    maxwell: [f64; 6],
    /// Sub-steps taken since rest.
    steps: u64,
    /// Time passed to `advance` not yet integrated, s.
    carry_s: f64,
    dead_steps: u64,
    coords: [Coordinate; 6],
}

/// The material constants of one configuration coordinate.
#[derive(Clone, Copy, Debug)]
struct Coordinate {
    stiffness: f64,
    maxwell_stiffness: f64,
    inertia: f64,
    damping: f64,
}

/// The base plate's frame: at `(0, 0, z)`, its axis (local +z) pointing down.
fn base_frame(base_plate_z_m: f64) -> (Matrix3<f64>, Vector3<f64>) {
    #[rustfmt::skip]
    let flip = Matrix3::new(
        1.0, 0.0, 0.0,
        0.0, -1.0, 0.0,
        0.0, 0.0, -1.0,
    );
    (flip, Vector3::new(0.0, 0.0, base_plate_z_m))
}

impl Plant {
    /// A plant at rest carrying `payload_kg` at its tip.
    pub fn new(p: &PlantParams, payload_kg: f64) -> Result<Self, PlantError> {
        p.validate("")?;
        check_payload(payload_kg)?;
        let omega = std::f64::consts::TAU * p.natural_hz;
        let coords = std::array::from_fn(|j| {
            let axial = j % 3 == 0;
            let stiffness = if axial {
                p.axial_stiffness_n_m
            } else {
                p.bending_stiffness_nm_rad
            };
            let maxwell_stiffness = p.maxwell_stiffness_ratio * stiffness;
            let instant = stiffness + maxwell_stiffness;
            let inertia = instant / (omega * omega);
            Coordinate {
                stiffness,
                maxwell_stiffness,
                inertia,
                damping: 2.0 * p.damping_ratio * (instant * inertia).sqrt(),
            }
        });
        let mut plant = Self {
            p: p.clone(),
            payload_kg,
            commanded: [0.0; 6],
            in_flight: VecDeque::with_capacity(8),
            setpoint: [0.0; 6],
            pressure: [0.0; 6],
            q: [0.0; 6],
            velocity: [0.0; 6],
            maxwell: [0.0; 6],
            steps: 0,
            carry_s: 0.0,
            dead_steps: (p.valve_dead_time_s / p.substep_s).round() as u64,
            coords,
        };
        plant.rest();
        Ok(plant)
    }

    /// Back to rest: every pressure and set-point zero, the arm hanging settled.
    pub fn rest(&mut self) {
        self.commanded = [0.0; 6];
        self.in_flight.clear();
        self.setpoint = [0.0; 6];
        self.pressure = [0.0; 6];
        self.velocity = [0.0; 6];
        self.maxwell = [0.0; 6];
        self.steps = 0;
        self.carry_s = 0.0;
        // Hanging straight, gravity lies along both axes and bends nothing; it stretches each
        // module by half its own weight plus everything below it (a straight arc's centroid
        // moves by ½ per unit of length, everything beyond its end by 1), exactly the static
        // balance `step` would settle to.
        let g = self.p.gravity_m_s2;
        let m = self.p.module_mass_kg;
        let proximal_load = g * (0.5 * m + m + self.payload_kg);
        let distal_load = g * (0.5 * m + self.payload_kg);
        self.q = [
            self.p.rest_length_m + proximal_load / self.coords[0].stiffness,
            0.0,
            0.0,
            self.p.rest_length_m + distal_load / self.coords[3].stiffness,
            0.0,
            0.0,
        ];
    }

    /// Changes the payload at the tip; the arm responds from where it is.
    pub fn set_payload(&mut self, payload_kg: f64) -> Result<(), PlantError> {
        check_payload(payload_kg)?;
        self.payload_kg = payload_kg;
        Ok(())
    }

    /// The payload at the tip, kg.
    pub fn payload_kg(&self) -> f64 {
        self.payload_kg
    }

    /// New valve set-points (proximal 1–3, distal 1–3), kPa; they reach the valves after the
    /// dead time. A non-finite set-point or one outside 0..=400 kPa is refused, and the previous
    /// command stays.
    pub fn command(&mut self, kpa: &[f64; 6]) -> Result<(), PlantError> {
        if let Some(chamber) = kpa
            .iter()
            .position(|v| !(v.is_finite() && (0.0..=MAX_KPA).contains(v)))
        {
            return Err(PlantError::Pressure {
                chamber,
                kpa: kpa[chamber],
            });
        }
        self.commanded = *kpa;
        let due = self.steps + self.dead_steps;
        match self.in_flight.back_mut() {
            Some((at, setpoint)) if *at == due => *setpoint = *kpa,
            _ => self.in_flight.push_back((due, *kpa)),
        }
        Ok(())
    }

    /// The last accepted set-points, kPa.
    pub fn commanded(&self) -> [f64; 6] {
        self.commanded
    }

    /// Integrates `dt_s` seconds in fixed sub-steps (a remainder shorter than a sub-step is
    /// carried to the next call); a non-finite or non-positive `dt_s` does nothing.
    pub fn advance(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let h = self.p.substep_s;
        self.carry_s += dt_s;
        // The tolerance makes 0.1 s exactly 50 steps of 2 ms despite rounding.
        let n = ((self.carry_s / h) + 1e-9).floor();
        for _ in 0..n as u64 {
            self.step(h);
        }
        self.carry_s = (self.carry_s - n * h).max(0.0);
    }

    /// The true end-effector and mid-section points, m.
    pub fn points(&self) -> Points {
        let (_, mid, _, ee) = self.frames();
        Points {
            ee: ee.into(),
            mid: mid.into(),
        }
    }

    /// The frames of the mid-section and of the tip (local z along the body, away from the
    /// base; local x, y the base plate's x, −y carried along the bend), for placing markers.
    pub fn sections(&self) -> [Isometry3<f64>; 2] {
        let (r_mid, mid, r_ee, ee) = self.frames();
        let iso = |r: Matrix3<f64>, t: Vector3<f64>| {
            let rotation =
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
            Isometry3::from_parts(Translation3::from(t), rotation)
        };
        [iso(r_mid, mid), iso(r_ee, ee)]
    }

    /// The chamber pressures now (proximal 1–3, distal 1–3), kPa.
    pub fn pressures(&self) -> [f64; 6] {
        self.pressure
    }

    /// The proximal and the distal module's shape now.
    pub fn shapes(&self) -> [ModuleShape; 2] {
        std::array::from_fn(|m| {
            let q = &self.q[3 * m..3 * m + 3];
            ModuleShape {
                length_m: q[0],
                bend_rad: q[1].hypot(q[2]),
            }
        })
    }

    fn frames(&self) -> (Matrix3<f64>, Vector3<f64>, Matrix3<f64>, Vector3<f64>) {
        let (r0, t0) = base_frame(self.p.base_plate_z_m);
        let prox = kinematics::local(&self.q[0..3]);
        let dist = kinematics::local(&self.q[3..6]);
        let r_mid = r0 * prox.rotation;
        let mid = t0 + r0 * prox.end;
        (r_mid, mid, r_mid * dist.rotation, mid + r_mid * dist.end)
    }

    /// The free configuration the chamber pressures ask for.
    fn free_configuration(&self) -> [f64; 6] {
        let mut free = [0.0; 6];
        for m in 0..2 {
            let lengths: [f64; 3] = std::array::from_fn(|i| {
                self.p.rest_length_m * (1.0 + self.p.strain(self.pressure[3 * m + i]))
            });
            let c = kinematics::configuration(&lengths, self.p.chamber_offset_m);
            free[3 * m..3 * m + 3].copy_from_slice(&c);
        }
        free
    }

    /// `−∂V/∂q` of the weights' potential, by central differences.
    fn gravity_force(&self) -> [f64; 6] {
        let g = self.p.gravity_m_s2;
        if g == 0.0 {
            return [0.0; 6];
        }
        let (m, load) = (self.p.module_mass_kg, self.payload_kg);
        let (r0, t0) = base_frame(self.p.base_plate_z_m);
        // Only heights matter: z of r0·v is −v_z.
        let dist = kinematics::local(&self.q[3..6]);
        let potential_given_proximal = |q: &[f64]| {
            let prox = kinematics::local(q);
            let r_mid = r0 * prox.rotation;
            let mid = t0 + r0 * prox.end;
            let z_prox = t0.z - prox.centroid.z;
            let z_dist = mid.z + (r_mid * dist.centroid).z;
            let z_tip = mid.z + (r_mid * dist.end).z;
            g * (m * (z_prox + z_dist) + load * z_tip)
        };
        let prox = kinematics::local(&self.q[0..3]);
        let r_mid = r0 * prox.rotation;
        let potential_given_distal = |q: &[f64]| {
            let d = kinematics::local(q);
            // The proximal module's own weight is the same on both sides of the difference.
            g * (m * (r_mid * d.centroid).z + load * (r_mid * d.end).z)
        };
        // Central differences: a forward difference's bias (½·V''·h) would push the straight,
        // hanging arm off its own equilibrium.
        const H: f64 = 1e-5;
        let mut force = [0.0; 6];
        for j in 0..3 {
            let (mut up, mut down) = (
                [self.q[0], self.q[1], self.q[2]],
                [self.q[0], self.q[1], self.q[2]],
            );
            up[j] += H;
            down[j] -= H;
            force[j] =
                -(potential_given_proximal(&up) - potential_given_proximal(&down)) / (2.0 * H);
            let (mut up, mut down) = (
                [self.q[3], self.q[4], self.q[5]],
                [self.q[3], self.q[4], self.q[5]],
            );
            up[j] += H;
            down[j] -= H;
            force[3 + j] =
                -(potential_given_distal(&up) - potential_given_distal(&down)) / (2.0 * H);
        }
        force
    }

    fn step(&mut self, h: f64) {
        while let Some(&(due, setpoint)) = self.in_flight.front() {
            if due > self.steps {
                break;
            }
            self.setpoint = setpoint;
            self.in_flight.pop_front();
        }
        let slew = self.p.valve_slew_kpa_s;
        for (p, target) in self.pressure.iter_mut().zip(self.setpoint) {
            let rate = ((target - *p) / self.p.valve_time_constant_s).clamp(-slew, slew);
            *p = (*p + rate * h).clamp(0.0, MAX_KPA);
        }
        let free = self.free_configuration();
        let gravity = self.gravity_force();
        let decay = (-h / self.p.maxwell_time_s).exp();
        // The Maxwell arm's force after a constant-rate strain increment δ over h, exactly:
        // σ ← σ·e^{−h/τ} + k₁ δ (τ/h)(1 − e^{−h/τ}).
        let gain = self.p.maxwell_time_s / h * (1.0 - decay);
        for j in 0..6 {
            let c = &self.coords[j];
            let force = c.stiffness * (free[j] - self.q[j])
                - self.maxwell[j]
                - c.damping * self.velocity[j]
                + gravity[j];
            self.velocity[j] += force / c.inertia * h;
            let delta = self.velocity[j] * h;
            self.q[j] += delta;
            self.maxwell[j] = self.maxwell[j] * decay + c.maxwell_stiffness * delta * gain;
        }
        self.steps += 1;
    }
}

fn check_payload(kg: f64) -> Result<(), PlantError> {
    if kg.is_finite() && (0.0..=MAX_PAYLOAD_KG).contains(&kg) {
        Ok(())
    } else {
        Err(PlantError::Payload { kg })
    }
}
