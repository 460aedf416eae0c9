//! The learned forward models of the arm (the paper's §III): what each is ([`ModelSpec`]), the
//! scaling around it ([`Scaling`]), its input vector ([`write_input`]), its weights file (the
//! shared [`crate::nn::Weights`]), its inference ([`ForwardModel`], `engine.rs`) and its
//! fitting ([`fit`]).
//!
//! Three kinds, Table I's three columns, each for a history `T`:
//! - **`ann_eq2`** (first model, ANN): eq. 2, `(w, τ_t, x_t, …, x_{t−T}) → x_{t+1}`, a
//!   perceptron of 2 × 64 sigmoid units (the paper's search result), linear output;
//! - **`lstm`** (second model, LSTM): eq. 3 fed to an LSTM one step at a time, `(w, τ_k, x_k)`
//!   for `k = t − T ..= t` from zero state, a linear head on the last step;
//! - **`ann_eq3`** (second model, ANN): eq. 3's inputs flattened,
//!   `(w, τ_t, …, τ_{t−T}, x_t, …, x_{t−T}) → x_{t+1}`, the same perceptron as `ann_eq2`.
//!
//! `x` is both tracked points, end-effector then mid-section (the LSTM "also predicts the
//! mid-section positions"; the paper's eq. 1 writes `x` for the robot's positions). Scaling as
//! in §III-B: positions and pressures to `[−1, 1]` (positions by the training set's range per
//! axis, pressures by the 0–350 kPa actuation range), the payload `w` to `[0, 1]` with 1 =
//! 165 g. The steps inside every input vector are oldest first.
//!
//! The paper names neither the LSTM's size nor its activations (it searched 32–256 units and
//! ReLU / sigmoid / tanh); ours: one layer of 64 units with the standard sigmoid gates and tanh
//! cell (Keras's and PyTorch's default), the same width as the ANN.

use crate::nn::{Activation, Affine, Architecture, LstmSpec, MlpSpec, ScaleForm, WeightsError};

use super::dataset::{TAU_DIM, X_DIM};

mod engine;
pub mod fit;

pub use engine::ForwardModel;

/// A forward model's weights.
pub type Weights = crate::nn::Weights<ModelSpec>;

/// The payload that scales to `w = 1`, g (the paper's heaviest, §III-B).
pub const FULL_PAYLOAD_G: f64 = 165.0;
/// The pressure range the actions use, kPa (§IV-A), which scales to `[−1, 1]`.
pub const TAU_RANGE_KPA: f64 = 350.0;
/// Values per LSTM step: `w`, `τ`, `x`.
pub const STEP_DIM: usize = 1 + TAU_DIM + X_DIM;

/// Which column of Table I.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Perceptron on eq. 2's inputs.
    AnnEq2,
    /// LSTM on eq. 3's inputs.
    Lstm,
    /// Perceptron on eq. 3's inputs.
    AnnEq3,
}

impl ModelKind {
    /// Every kind, in Table I's column order.
    pub const ALL: [ModelKind; 3] = [ModelKind::AnnEq2, ModelKind::Lstm, ModelKind::AnnEq3];

    /// Its name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::AnnEq2 => "ann_eq2",
            ModelKind::Lstm => "lstm",
            ModelKind::AnnEq3 => "ann_eq3",
        }
    }
}

/// What a forward model is: its kind, its history and its sizes.
#[derive(Clone, Debug, PartialEq, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// The kind.
    pub kind: ModelKind,
    /// The history `T` (past steps besides the current one), 1..=8.
    pub history: usize,
    /// Hidden widths: the perceptrons' layers (default 64, 64), or the LSTM's stacked layers,
    /// all one width (default one of 64).
    #[serde(default)]
    pub hidden: Option<Vec<usize>>,
}

/// Why a model's sizes were refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SpecError {
    /// A history outside 1..=8.
    #[error("history: expected 1..=8 past steps")]
    History,
    /// No hidden layer, too many, a width outside 1..=256, or LSTM layers of unequal widths.
    #[error("hidden: 1..=4 layers of 1..=256 units (an LSTM's all of one width)")]
    Hidden,
}

impl ModelSpec {
    /// The paper's sizes for `kind` at history `history`.
    pub fn paper(kind: ModelKind, history: usize) -> Self {
        Self {
            kind,
            history,
            hidden: None,
        }
    }

    /// The hidden widths, defaults filled in.
    pub fn widths(&self) -> Vec<usize> {
        self.hidden.clone().unwrap_or_else(|| match self.kind {
            ModelKind::Lstm => vec![64],
            _ => vec![64, 64],
        })
    }

    /// Steps in a window: `T + 1`.
    pub fn steps(&self) -> usize {
        self.history + 1
    }

    /// Values of the input vector (of one LSTM step, for the LSTM).
    pub fn input_dim(&self) -> usize {
        let s = self.steps();
        match self.kind {
            ModelKind::AnnEq2 => 1 + TAU_DIM + X_DIM * s,
            ModelKind::AnnEq3 => 1 + (TAU_DIM + X_DIM) * s,
            ModelKind::Lstm => STEP_DIM,
        }
    }

    /// The perceptron (ANN kinds).
    pub fn mlp(&self) -> MlpSpec {
        MlpSpec::new(self.input_dim(), &self.widths(), X_DIM, Activation::Sigmoid)
    }

    /// The LSTM (LSTM kind).
    pub fn lstm(&self) -> LstmSpec {
        let w = self.widths();
        LstmSpec {
            input: STEP_DIM,
            hidden: w.first().copied().unwrap_or(64),
            layers: w.len(),
            output: X_DIM,
        }
    }

    /// Checks the sizes.
    pub fn check(&self) -> Result<(), SpecError> {
        if !(1..=8).contains(&self.history) {
            return Err(SpecError::History);
        }
        let w = self.widths();
        let ok = (1..=4).contains(&w.len())
            && w.iter().all(|h| (1..=256).contains(h))
            && (self.kind != ModelKind::Lstm || w.iter().all(|h| *h == w[0]));
        if ok { Ok(()) } else { Err(SpecError::Hidden) }
    }

    /// The architecture string stored with the weights (`ann_eq2-T3-2x64-sigmoid`,
    /// `lstm-T3-1x64`).
    pub fn architecture(&self) -> String {
        let w = self.widths();
        match self.kind {
            ModelKind::Lstm => format!("lstm-T{}-{}x{}", self.history, w.len(), w[0]),
            k => {
                let h: Vec<String> = w.iter().map(usize::to_string).collect();
                format!("{}-T{}-{}-sigmoid", k.name(), self.history, h.join("x"))
            }
        }
    }
}

impl Architecture for ModelSpec {
    fn model(&self) -> String {
        format!("forward.{}", self.kind.name())
    }

    fn architecture(&self) -> String {
        ModelSpec::architecture(self)
    }

    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = match self.kind {
            ModelKind::Lstm => self.lstm().network_shapes(),
            _ => self.mlp().tensor_shapes_under("net"),
        };
        v.extend(Affine::tensor_shapes("tau", TAU_DIM));
        v.extend(Affine::tensor_shapes("x", X_DIM));
        v
    }
}

/// The scaling of pressures and positions to the networks' `[−1, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Scaling {
    /// Pressures, kPa.
    pub tau: Affine,
    /// Positions `[ee, mid]`, m.
    pub x: Affine,
}

impl Scaling {
    /// Pressures by the actuation range, positions by the range of `xs` per axis (at least
    /// 1 mm wide, so a still axis does not blow up).
    pub fn fit<'a>(xs: impl IntoIterator<Item = &'a [f64; X_DIM]>) -> Self {
        let (mut lo, mut hi) = ([f64::INFINITY; X_DIM], [f64::NEG_INFINITY; X_DIM]);
        for x in xs {
            for k in 0..X_DIM {
                lo[k] = lo[k].min(x[k]);
                hi[k] = hi[k].max(x[k]);
            }
        }
        let mut x = Affine::identity(X_DIM, ScaleForm::Gain);
        for k in 0..X_DIM {
            if lo[k] <= hi[k] {
                x.offset[k] = (0.5 * (lo[k] + hi[k])) as f32;
                x.scale[k] = (2.0 / (hi[k] - lo[k]).max(1e-3)) as f32;
            }
        }
        Self::with_x(x)
    }

    /// Pressures by the actuation range (the same for every model), positions by `x`.
    pub fn with_x(x: Affine) -> Self {
        let half = (0.5 * TAU_RANGE_KPA) as f32;
        Self {
            tau: Affine {
                offset: vec![half; TAU_DIM],
                scale: vec![1.0 / half; TAU_DIM],
                form: ScaleForm::Gain,
            },
            x,
        }
    }
}

impl Weights {
    /// The scaling stored with the weights; an error names a missing tensor or a zero scale.
    pub fn scaling(&self) -> Result<Scaling, WeightsError> {
        Ok(Scaling {
            tau: self.affine("tau", ScaleForm::Gain, TAU_DIM)?,
            x: self.affine("x", ScaleForm::Gain, X_DIM)?,
        })
    }

    /// Stores `s` into the tensors.
    pub fn set_scaling(&mut self, s: &Scaling) {
        self.set_affine("tau", &s.tau);
        self.set_affine("x", &s.x);
    }
}

/// Writes a window's input into `out` (`spec.input_dim()` values, or `steps × STEP_DIM` for
/// the LSTM's sequence) from the scaled payload `w` and the window's scaled pressures `tau`
/// and positions `x` (`steps × 6` each, oldest first). The one function training and inference
/// both call, so the two cannot disagree on the layout.
pub fn write_input(spec: &ModelSpec, w: f32, tau: &[f32], x: &[f32], out: &mut [f32]) {
    let s = spec.steps();
    debug_assert_eq!(tau.len(), s * TAU_DIM);
    debug_assert_eq!(x.len(), s * X_DIM);
    match spec.kind {
        ModelKind::Lstm => {
            for k in 0..s {
                let row = &mut out[k * STEP_DIM..(k + 1) * STEP_DIM];
                row[0] = w;
                row[1..1 + TAU_DIM].copy_from_slice(&tau[k * TAU_DIM..(k + 1) * TAU_DIM]);
                row[1 + TAU_DIM..].copy_from_slice(&x[k * X_DIM..(k + 1) * X_DIM]);
            }
        }
        ModelKind::AnnEq2 => {
            out[0] = w;
            out[1..1 + TAU_DIM].copy_from_slice(&tau[(s - 1) * TAU_DIM..]);
            out[1 + TAU_DIM..].copy_from_slice(x);
        }
        ModelKind::AnnEq3 => {
            out[0] = w;
            out[1..1 + s * TAU_DIM].copy_from_slice(tau);
            out[1 + s * TAU_DIM..].copy_from_slice(x);
        }
    }
}

/// Length of the buffer [`write_input`] fills.
pub fn input_len(spec: &ModelSpec) -> usize {
    match spec.kind {
        ModelKind::Lstm => spec.steps() * STEP_DIM,
        _ => spec.input_dim(),
    }
}

#[cfg(test)]
mod tests;
