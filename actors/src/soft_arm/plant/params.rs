//! The plant's parameters, each with its unit and where its value comes from.
//!
//! Three kinds of source: a figure of the paper (§II-A), a value derived from two of them (the
//! chamber offset), and "ours" — a number the paper leaves open, either chosen from the order of
//! the hardware (valves, markers) or fitted so that a figure of the paper comes out (the strain
//! exponent, the stiffnesses, the frame offset); `docs/soft_arm.md` lists which fit which.

use serde::Deserialize;

use runtime_core::ParamError;

/// The robot's build, its valves and its material, calibrated to the paper's figures by default.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantParams {
    /// Rest length of each module (chambers at 0 kPa, unloaded), m. Paper §II-A: L₀ ≈ 220 mm.
    #[serde(default = "d::rest_length")]
    pub rest_length_m: f64,
    /// Distance of each chamber's axis from the module's axis, m. Derived: one chamber at
    /// +47 % bends a constant-curvature module by θ = 2·0.47·L₀/(3d), and θ_max ≈ 137° (§II-A)
    /// gives d = 28.8 mm.
    #[serde(default = "d::chamber_offset")]
    pub chamber_offset_m: f64,
    /// Chamber strain at 400 kPa (steady state, a module on its own). Paper §II-A: ΔL_max ≈ 47 %.
    #[serde(default = "d::max_strain")]
    pub max_strain: f64,
    /// Exponent n of the strain curve ε(p) = ε_max·(p / 400 kPa)ⁿ. Ours, fitted to the babbled
    /// z extent (17 cm, §II-A): a linear curve (n = 1) stretches the arm far more than that.
    #[serde(default = "d::strain_exponent")]
    pub strain_exponent: f64,
    /// Time from a command to the regulator's first response, s. Ours (a proportional pressure
    /// regulator's order; the paper names the valves' delay without a figure).
    #[serde(default = "d::valve_dead_time")]
    pub valve_dead_time_s: f64,
    /// Time constant of the regulator's first-order pressure response, s. Ours (regulator
    /// datasheets' ~0.1 s order).
    #[serde(default = "d::valve_time_constant")]
    pub valve_time_constant_s: f64,
    /// Fastest change of a chamber's pressure, kPa/s. Ours (the regulator's flow limit).
    #[serde(default = "d::valve_slew")]
    pub valve_slew_kpa_s: f64,
    /// Equilibrium axial stiffness of a module (its length against a force along its axis), N/m.
    /// Ours: the order of the chambers' pressure force over the 47 % elongation.
    #[serde(default = "d::axial_stiffness")]
    pub axial_stiffness_n_m: f64,
    /// Equilibrium bending stiffness of a module (its bending angle against a moment), N·m/rad.
    /// Ours, fitted to the 165 g payload's shrink of the babbled x/y range (≈ 25 %, §V-B).
    #[serde(default = "d::bending_stiffness")]
    pub bending_stiffness_nm_rad: f64,
    /// Stiffness of the Maxwell arm of the standard linear solid, as a multiple of the
    /// equilibrium stiffness. Ours: the material's fast share of a step is 1/(1 + this).
    #[serde(default = "d::maxwell_ratio")]
    pub maxwell_stiffness_ratio: f64,
    /// Relaxation time of the Maxwell arm, s. Ours: the creep that leaves a 0.1 s step well short
    /// of its steady state, settled within about a second (TPU's delay, §II-A, no figure).
    #[serde(default = "d::maxwell_time")]
    pub maxwell_time_s: f64,
    /// Natural frequency of each configuration coordinate (its modal inertia against its
    /// instantaneous stiffness), Hz. Ours: light inertia, no visible ringing at 10 Hz.
    #[serde(default = "d::natural")]
    pub natural_hz: f64,
    /// Damping ratio of each configuration coordinate. Ours.
    #[serde(default = "d::damping")]
    pub damping_ratio: f64,
    /// Mass of each module (TPU body, rings, PLA terminals), kg. Ours (not in the paper).
    #[serde(default = "d::module_mass")]
    pub module_mass_kg: f64,
    /// Gravitational acceleration, m/s². Standard gravity; 0 gives a module "on its own".
    #[serde(default = "d::gravity")]
    pub gravity_m_s2: f64,
    /// Height of the proximal base plate above the frame's origin, m. Ours, fitted so that the
    /// tip hangs at z ≈ −420 mm at rest (Fig. 7): the paper does not say where its origin is,
    /// and two 220 mm modules hanging from z = 0 would put the tip at −440 mm.
    #[serde(default = "d::base_plate_z")]
    pub base_plate_z_m: f64,
    /// Integration step inside `advance`, s. Ours (fine against the 0.1 s valve and the
    /// natural frequency).
    #[serde(default = "d::substep")]
    pub substep_s: f64,
}

mod d {
    pub fn rest_length() -> f64 {
        0.220
    }
    pub fn chamber_offset() -> f64 {
        0.0288
    }
    pub fn max_strain() -> f64 {
        0.47
    }
    pub fn strain_exponent() -> f64 {
        6.25
    }
    pub fn valve_dead_time() -> f64 {
        0.02
    }
    pub fn valve_time_constant() -> f64 {
        0.1
    }
    pub fn valve_slew() -> f64 {
        2000.0
    }
    pub fn axial_stiffness() -> f64 {
        2290.0
    }
    pub fn bending_stiffness() -> f64 {
        0.95
    }
    pub fn maxwell_ratio() -> f64 {
        0.5
    }
    pub fn maxwell_time() -> f64 {
        0.2
    }
    pub fn natural() -> f64 {
        4.0
    }
    pub fn damping() -> f64 {
        0.9
    }
    pub fn module_mass() -> f64 {
        0.15
    }
    pub fn gravity() -> f64 {
        9.81
    }
    pub fn base_plate_z() -> f64 {
        0.0213
    }
    pub fn substep() -> f64 {
        0.002
    }
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            rest_length_m: d::rest_length(),
            chamber_offset_m: d::chamber_offset(),
            max_strain: d::max_strain(),
            strain_exponent: d::strain_exponent(),
            valve_dead_time_s: d::valve_dead_time(),
            valve_time_constant_s: d::valve_time_constant(),
            valve_slew_kpa_s: d::valve_slew(),
            axial_stiffness_n_m: d::axial_stiffness(),
            bending_stiffness_nm_rad: d::bending_stiffness(),
            maxwell_stiffness_ratio: d::maxwell_ratio(),
            maxwell_time_s: d::maxwell_time(),
            natural_hz: d::natural(),
            damping_ratio: d::damping(),
            module_mass_kg: d::module_mass(),
            gravity_m_s2: d::gravity(),
            base_plate_z_m: d::base_plate_z(),
            substep_s: d::substep(),
        }
    }
}

impl PlantParams {
    /// Checks that the robot can exist and be integrated; the error names the field under
    /// `prefix` (e.g. `plant.`).
    pub fn validate(&self, prefix: &str) -> Result<(), ParamError> {
        let f = |name: &str| format!("{prefix}{name}");
        ParamError::positive(&f("rest_length_m"), self.rest_length_m)?;
        ParamError::positive(&f("chamber_offset_m"), self.chamber_offset_m)?;
        if self.chamber_offset_m >= 0.5 * self.rest_length_m {
            return Err(ParamError::new(
                f("chamber_offset_m"),
                "expected less than half the rest length",
            ));
        }
        ParamError::non_negative(&f("max_strain"), self.max_strain)?;
        if self.max_strain > 2.0 {
            return Err(ParamError::new(
                f("max_strain"),
                "expected at most 2 (200 %)",
            ));
        }
        ParamError::positive(&f("strain_exponent"), self.strain_exponent)?;
        ParamError::non_negative(&f("valve_dead_time_s"), self.valve_dead_time_s)?;
        if self.valve_dead_time_s > 1.0 {
            return Err(ParamError::new(
                f("valve_dead_time_s"),
                "expected at most 1 s",
            ));
        }
        ParamError::positive(&f("valve_time_constant_s"), self.valve_time_constant_s)?;
        ParamError::positive(&f("valve_slew_kpa_s"), self.valve_slew_kpa_s)?;
        ParamError::positive(&f("axial_stiffness_n_m"), self.axial_stiffness_n_m)?;
        ParamError::positive(
            &f("bending_stiffness_nm_rad"),
            self.bending_stiffness_nm_rad,
        )?;
        ParamError::non_negative(&f("maxwell_stiffness_ratio"), self.maxwell_stiffness_ratio)?;
        ParamError::positive(&f("maxwell_time_s"), self.maxwell_time_s)?;
        ParamError::positive(&f("natural_hz"), self.natural_hz)?;
        ParamError::positive(&f("damping_ratio"), self.damping_ratio)?;
        ParamError::non_negative(&f("module_mass_kg"), self.module_mass_kg)?;
        ParamError::non_negative(&f("gravity_m_s2"), self.gravity_m_s2)?;
        if !self.base_plate_z_m.is_finite() {
            return Err(ParamError::new(
                f("base_plate_z_m"),
                "expected a finite number",
            ));
        }
        ParamError::positive(&f("substep_s"), self.substep_s)?;
        // Semi-implicit Euler needs ω·h well below 2, and the valve and the Maxwell arm want
        // several steps per time constant.
        let omega = std::f64::consts::TAU * self.natural_hz;
        let finest = self.valve_time_constant_s.min(self.maxwell_time_s);
        if !(omega * self.substep_s <= 0.5 && self.substep_s <= 0.2 * finest) {
            return Err(ParamError::new(
                f("substep_s"),
                "expected 2π·natural_hz·substep_s ≤ 0.5 and at most a fifth of the valve's and \
                 the Maxwell arm's time constants",
            ));
        }
        Ok(())
    }

    /// Steady-state chamber strain at `kpa` (clamped into 0..=400 kPa).
    pub fn strain(&self, kpa: f64) -> f64 {
        let x = (kpa / super::MAX_KPA).clamp(0.0, 1.0);
        self.max_strain * x.powf(self.strain_exponent)
    }
}
