//! The learned forward models of the robot: what each is ([`ModelSpec`]), their weights files
//! (the shared [`crate::nn::Weights`]), and their batched inference ([`ForwardModel`],
//! `forward.rs`; on a GPU, [`super::gpu`]).
//!
//! Four kinds share one interface ([`ForwardModel::predict`]: the tip after input `u` from tip
//! `x`) so that the controller and the study treat them alike:
//!
//! - **ANODE** (the paper's model): the tip is the end of a flow in an augmented space,
//!   `z′ = f_θ(z, ũ)`, `z(0) = 0 ∈ ℝ^{3+p}`, over `t ∈ [0, 1]` with the input held constant, then
//!   `x = z(1)[0..3]` (de-normalised). The flow plays the part the backbone's arc length plays in
//!   the Cosserat model (`x = r(ℓ)`, appendix eq. 12): a smooth field integrated from the base,
//!   so one field explains all inputs and the map from `u` to `x` extrapolates smoothly.
//!   Integrated by ABM4 or RK4 ([`super::solver`]).
//! - **NODE**: the same flow without the augmented dimensions (`p = 0`, `z ∈ ℝ³`), the
//!   comparison of the paper's appendix §6.
//! - **MLP** (the paper's FNN): `x = g(ũ)`, a static map.
//! - **NARX**: `x_{t+1} = g(x̃_t, ũ_t)`, one step of the recorded dynamics.
//!
//! Inputs and tips are normalised with gains (`ũ = (u − u_offset)·u_scale`,
//! `x = x̃ / x_scale + x_offset`), constants stored beside the weights (`norm.u_*`,
//! `norm.x_*`). A weights file is safetensors with PyTorch names (`net.{2k}.weight|bias`),
//! metadata `model`, `architecture`, `version`; loading checks every tensor's presence, shape
//! and finiteness and names what is wrong.

use crate::nn::{
    Activation, Affine, Architecture, MlpSpec, Normalisation, ScaleForm, WeightsError,
};

use super::solver::Method;

mod forward;

pub use forward::{CHUNK, ForwardModel};

/// A forward model's weights.
pub type Weights = crate::nn::Weights<ModelSpec>;

/// Which model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Augmented neural ODE.
    Anode,
    /// Feed-forward `u → x`.
    Mlp,
    /// Recurrent `(x_t, u_t) → x_{t+1}`.
    Narx,
    /// Neural ODE: the ANODE's flow in the tip's own three dimensions (`p = 0`).
    Node,
}

impl ModelKind {
    /// Its name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Anode => "anode",
            ModelKind::Mlp => "mlp",
            ModelKind::Narx => "narx",
            ModelKind::Node => "node",
        }
    }

    /// Whether the tip is the end of a flow (ANODE, NODE): fitted to a few points, solved by
    /// [`Method`].
    pub fn is_flow(self) -> bool {
        matches!(self, ModelKind::Anode | ModelKind::Node)
    }
}

/// What a model is: its kind and sizes.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// The kind.
    pub kind: ModelKind,
    /// Hidden layer widths (the paper: 64, 32, 16).
    #[serde(default = "d::hidden")]
    pub hidden: Vec<usize>,
    /// ANODE: augmented dimensions p (absent: the paper's 64); NODE: none (absent or 0).
    #[serde(default)]
    pub augment: Option<usize>,
    /// ANODE, NODE: the solver.
    #[serde(default = "d::method")]
    pub method: Method,
    /// ANODE, NODE: solver steps over the unit interval.
    #[serde(default = "d::steps")]
    pub steps: usize,
}

mod d {
    use super::Method;
    pub fn hidden() -> Vec<usize> {
        vec![64, 32, 16]
    }
    pub const AUGMENT: usize = 64;
    pub fn method() -> Method {
        Method::Abm4
    }
    pub fn steps() -> usize {
        4
    }
}

impl ModelSpec {
    /// A model of `kind` with the paper's sizes.
    pub fn paper(kind: ModelKind) -> Self {
        Self {
            kind,
            hidden: d::hidden(),
            augment: None,
            method: d::method(),
            steps: d::steps(),
        }
    }

    /// Augmented dimensions p: the ANODE's (default 64), 0 for every other kind.
    pub fn augment(&self) -> usize {
        match self.kind {
            ModelKind::Anode => self.augment.unwrap_or(d::AUGMENT),
            _ => 0,
        }
    }

    /// Width of the flow's state (3 + p) for the ANODE and NODE; 3 otherwise.
    pub fn state_dim(&self) -> usize {
        3 + self.augment()
    }

    /// The network: ELU between the layers, as in the paper.
    pub fn shape(&self) -> MlpSpec {
        let (input, output) = match self.kind {
            ModelKind::Anode | ModelKind::Node => (self.state_dim() + 3, self.state_dim()),
            ModelKind::Mlp => (3, 3),
            ModelKind::Narx => (6, 3),
        };
        MlpSpec::new(input, &self.hidden, output, Activation::Elu)
    }

    /// The architecture string stored with the weights.
    pub fn architecture(&self) -> String {
        let hidden: Vec<String> = self.hidden.iter().map(|h| h.to_string()).collect();
        match self.kind {
            ModelKind::Anode => format!(
                "anode-p{}-{}-{}x{}",
                self.augment(),
                hidden.join("x"),
                self.method.name(),
                self.steps
            ),
            ModelKind::Node => format!(
                "node-{}-{}x{}",
                hidden.join("x"),
                self.method.name(),
                self.steps
            ),
            k => format!("{}-{}", k.name(), hidden.join("x")),
        }
    }

    /// Checks sizes.
    pub fn check(&self) -> Result<(), SpecError> {
        if self.hidden.is_empty()
            || self.hidden.len() > 6
            || self.hidden.iter().any(|h| !(1..=256).contains(h))
        {
            return Err(SpecError::Hidden);
        }
        if self.kind == ModelKind::Anode && self.augment() > 128 {
            return Err(SpecError::Augment);
        }
        if self.kind == ModelKind::Node && self.augment.is_some_and(|p| p > 0) {
            return Err(SpecError::NodeAugmented);
        }
        if self.kind.is_flow() && !(1..=64).contains(&self.steps) {
            return Err(SpecError::Steps(self.kind.name()));
        }
        Ok(())
    }
}

/// Why a model's sizes were refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SpecError {
    /// No hidden layer, too many, or a width outside what the engines support.
    #[error("hidden: 1..=6 layers of 1..=256 units")]
    Hidden,
    /// More augmented dimensions than the engines support.
    #[error("anode: augment ≤ 128")]
    Augment,
    /// A NODE given augmented dimensions: that is an ANODE.
    #[error("node: no augmented dimensions (augment 0 or absent; kind: anode has them)")]
    NodeAugmented,
    /// A flow's integration steps per sample outside 1..=64.
    #[error("{0}: steps in 1..=64")]
    Steps(&'static str),
}

impl Architecture for ModelSpec {
    fn model(&self) -> String {
        self.kind.name().into()
    }

    fn architecture(&self) -> String {
        ModelSpec::architecture(self)
    }

    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = self.shape().tensor_shapes_under("net");
        v.extend(Affine::tensor_shapes("u", 3));
        v.extend(Affine::tensor_shapes("x", 3));
        v
    }
}

/// The normalisation from samples of inputs `u` and tips `x`: centred on their means, scaled by
/// their spreads (the largest deviation per axis, at least 0.1 mm for inputs and 1 mm for tips),
/// stored as gains.
pub fn fit_normalisation(u: &[[f64; 3]], x: &[[f64; 3]]) -> Normalisation {
    fn axis(v: &[[f64; 3]], floor: f64) -> Affine {
        let n = v.len().max(1) as f64;
        let mut offset = vec![0.0f32; 3];
        let mut scale = vec![1.0f32; 3];
        for i in 0..3 {
            let mean = v.iter().map(|s| s[i]).sum::<f64>() / n;
            let spread = v.iter().map(|s| (s[i] - mean).abs()).fold(floor, f64::max);
            offset[i] = mean as f32;
            scale[i] = (1.0 / spread) as f32;
        }
        Affine {
            offset,
            scale,
            form: ScaleForm::Gain,
        }
    }
    Normalisation {
        input: axis(u, 1e-4),
        output: axis(x, 1e-3),
    }
}

impl Weights {
    /// The normalisation stored with the weights: rods (`norm.u_*`) in, tips (`norm.x_*`)
    /// out; an error names a missing or short tensor, or a zero scale.
    pub fn normalisation(&self) -> Result<Normalisation, WeightsError> {
        Ok(Normalisation {
            input: self.affine("u", ScaleForm::Gain, 3)?,
            output: self.affine("x", ScaleForm::Gain, 3)?,
        })
    }

    /// Stores `norm` into the tensors.
    pub fn set_normalisation(&mut self, norm: &Normalisation) {
        self.set_affine("u", &norm.input);
        self.set_affine("x", &norm.output);
    }
}

#[cfg(test)]
pub(crate) mod tests;
