//! TRPO's settings: the paper's (Table II) where it gives them, SB2 `TRPO`'s defaults
//! otherwise (see [`crate::rl`] for the list and their sources).

use runtime_core::ParamError;
use serde::Deserialize;

use crate::nn::Activation;

/// The paper's training length, timesteps (Table II: 3 M).
pub const PAPER_TOTAL_TIMESTEPS: usize = 3_000_000;

/// TRPO's settings.
#[derive(Clone, Debug, PartialEq, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrpoConfig {
    /// Discount γ (the paper: 0.99).
    #[serde(default = "d::gamma")]
    pub gamma: f64,
    /// GAE's λ (the paper: 0.98; SB2 `lam`).
    #[serde(default = "d::lam")]
    pub lam: f64,
    /// Trust region δ, the most mean KL(π_old‖π_new) a step aims at (the paper: 0.005; SB2's
    /// default is 0.01).
    #[serde(default = "d::max_kl")]
    pub max_kl: f64,
    /// Transitions per update over all environments (the paper: 1024).
    #[serde(default = "d::timesteps_per_batch")]
    pub timesteps_per_batch: usize,
    /// Conjugate-gradient products per update (SB2: 10).
    #[serde(default = "d::cg_iters")]
    pub cg_iters: usize,
    /// Added to the Fisher matrix's diagonal (SB2: 0.01).
    #[serde(default = "d::cg_damping")]
    pub cg_damping: f64,
    /// Entropy bonus in the surrogate (SB2: 0).
    #[serde(default)]
    pub entcoeff: f64,
    /// Adam's step size for the value network (SB2 `vf_stepsize`: 3e-4).
    #[serde(default = "d::vf_stepsize")]
    pub vf_stepsize: f64,
    /// Epochs of value training per update (SB2: 3).
    #[serde(default = "d::vf_iters")]
    pub vf_iters: usize,
    /// Value minibatch size; the final partial minibatch of an epoch is dropped (SB2: 128).
    #[serde(default = "d::vf_batch_size")]
    pub vf_batch_size: usize,
    /// The Fisher-vector product uses every `fvp_stride`-th transition (SB2: 5).
    #[serde(default = "d::fvp_stride")]
    pub fvp_stride: usize,
    /// Line-search tries, each halving the step (SB2: 10).
    #[serde(default = "d::line_search_steps")]
    pub line_search_steps: usize,
    /// A step is refused if its mean KL exceeds this many δ (SB2: 1.5).
    #[serde(default = "d::kl_tolerance")]
    pub kl_tolerance: f64,
    /// The policy's hidden layers (the paper: 2 × 64).
    #[serde(default = "d::hidden")]
    pub policy_hidden: Vec<usize>,
    /// The value network's hidden layers (the paper: 2 × 64).
    #[serde(default = "d::hidden")]
    pub value_hidden: Vec<usize>,
    /// The activation of both networks' hidden layers (the paper: tanh).
    #[serde(default = "d::activation")]
    pub activation: Activation,
}

mod d {
    use crate::nn::Activation;

    pub fn gamma() -> f64 {
        0.99
    }
    pub fn lam() -> f64 {
        0.98
    }
    pub fn max_kl() -> f64 {
        0.005
    }
    pub fn timesteps_per_batch() -> usize {
        1024
    }
    pub fn cg_iters() -> usize {
        10
    }
    pub fn cg_damping() -> f64 {
        0.01
    }
    pub fn vf_stepsize() -> f64 {
        3e-4
    }
    pub fn vf_iters() -> usize {
        3
    }
    pub fn vf_batch_size() -> usize {
        128
    }
    pub fn fvp_stride() -> usize {
        5
    }
    pub fn line_search_steps() -> usize {
        10
    }
    pub fn kl_tolerance() -> f64 {
        1.5
    }
    pub fn hidden() -> Vec<usize> {
        vec![64, 64]
    }
    pub fn activation() -> Activation {
        Activation::Tanh
    }
}

impl Default for TrpoConfig {
    fn default() -> Self {
        Self {
            gamma: d::gamma(),
            lam: d::lam(),
            max_kl: d::max_kl(),
            timesteps_per_batch: d::timesteps_per_batch(),
            cg_iters: d::cg_iters(),
            cg_damping: d::cg_damping(),
            entcoeff: 0.0,
            vf_stepsize: d::vf_stepsize(),
            vf_iters: d::vf_iters(),
            vf_batch_size: d::vf_batch_size(),
            fvp_stride: d::fvp_stride(),
            line_search_steps: d::line_search_steps(),
            kl_tolerance: d::kl_tolerance(),
            policy_hidden: d::hidden(),
            value_hidden: d::hidden(),
            activation: d::activation(),
        }
    }
}

impl TrpoConfig {
    /// Checks the settings; `at` is where they sit in the parameters (`trpo`), for the error.
    pub fn check(&self, at: &str) -> Result<(), ParamError> {
        for (name, value) in [
            ("max_kl", self.max_kl),
            ("cg_damping", self.cg_damping),
            ("vf_stepsize", self.vf_stepsize),
            ("kl_tolerance", self.kl_tolerance),
        ] {
            ParamError::positive(&format!("{at}.{name}"), value)?;
        }
        ParamError::non_negative(&format!("{at}.entcoeff"), self.entcoeff)?;
        for (name, value) in [("gamma", self.gamma), ("lam", self.lam)] {
            if !(value.is_finite() && value > 0.0 && value <= 1.0) {
                return Err(ParamError::new(
                    format!("{at}.{name}"),
                    format!("expected a number in (0, 1], found {value}"),
                ));
            }
        }
        for (name, n) in [
            ("timesteps_per_batch", self.timesteps_per_batch),
            ("cg_iters", self.cg_iters),
            ("vf_iters", self.vf_iters),
            ("vf_batch_size", self.vf_batch_size),
            ("fvp_stride", self.fvp_stride),
            ("line_search_steps", self.line_search_steps),
        ] {
            if n == 0 {
                return Err(ParamError::new(format!("{at}.{name}"), "must be ≥ 1"));
            }
        }
        if self.vf_batch_size > self.timesteps_per_batch {
            return Err(ParamError::new(
                format!("{at}.vf_batch_size"),
                format!(
                    "must not exceed timesteps_per_batch ({}): the partial minibatch is dropped, \
                     so the value network would never train",
                    self.timesteps_per_batch
                ),
            ));
        }
        for (name, hidden) in [
            ("policy_hidden", &self.policy_hidden),
            ("value_hidden", &self.value_hidden),
        ] {
            if hidden.contains(&0) {
                return Err(ParamError::new(
                    format!("{at}.{name}"),
                    "layer sizes must be ≥ 1",
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_and_sb2s_and_bad_values_name_their_field() {
        let c: TrpoConfig = serde_json::from_str("{}").expect("defaults");
        assert_eq!(c, TrpoConfig::default());
        assert_eq!(
            (c.gamma, c.lam, c.max_kl, c.timesteps_per_batch),
            (0.99, 0.98, 0.005, 1024)
        );
        assert_eq!(
            (c.cg_iters, c.cg_damping, c.vf_iters, c.vf_batch_size),
            (10, 0.01, 3, 128)
        );
        assert!(c.check("trpo").is_ok());
        let refused = |json: &str| {
            let c: TrpoConfig = serde_json::from_str(json).expect("parse");
            c.check("trpo").expect_err("refused").field
        };
        assert_eq!(refused(r#"{"max_kl": 0}"#), "trpo.max_kl");
        assert_eq!(refused(r#"{"cg_damping": -1}"#), "trpo.cg_damping");
        assert_eq!(refused(r#"{"gamma": 1.5}"#), "trpo.gamma");
        assert_eq!(refused(r#"{"cg_iters": 0}"#), "trpo.cg_iters");
        assert_eq!(
            refused(r#"{"timesteps_per_batch": 64}"#),
            "trpo.vf_batch_size"
        );
        assert_eq!(
            refused(r#"{"policy_hidden": [64, 0]}"#),
            "trpo.policy_hidden"
        );
        assert!(serde_json::from_str::<TrpoConfig>(r#"{"max_kll": 0.1}"#).is_err());
    }
}
