//! The learning library every system builds on: layers and their allocation-free inference,
//! one weights-file type, and the candle training glue.
//!
//! What a new system's author finds here:
//! - **Layers**, each as an engine for the realtime path and a candle network for training
//!   that reads and writes the same tensors (PyTorch's names, so a model trained in PyTorch
//!   loads too): a perceptron with tanh, ReLU, ELU or sigmoid ([`mlp`]: [`Mlp`] batched,
//!   [`MlpInference`] one vector at a time, [`MlpNet`]), a stacked GRU over a window
//!   ([`gru`]: [`GruInference`], [`GruNet`]), a stacked LSTM, streaming or over a sequence
//!   ([`lstm`]: [`LstmInference`], [`LstmNet`]), a 1-D convolution with max pooling over a
//!   multi-channel signal such as a range scan ([`conv`]: [`ConvInference`], [`ConvNet`]).
//! - **Energy models** ([`energy`]): implicit behavioural cloning, `a = argmin_a E(o, a)`
//!   over a perceptron energy, trained by InfoNCE, with IBC's samplers (DFO, autoregressive
//!   DFO, Langevin MCMC).
//! - **Weights** ([`weights`]): [`Weights`] checked against an [`Architecture`], with the
//!   model, architecture, version and digest in the file's metadata, the normalisation beside
//!   the tensors ([`Affine`], [`Normalisation`]), and one error, [`WeightsError`].
//! - **Training** ([`train`]): named trainable tensors, PyTorch's initialisation, shuffled
//!   batches, Adam with its weight decay stated, gradient clipping, the held-out best iterate
//!   and early stopping; [`backprop`]: the perceptron's and the LSTM's gradients written out,
//!   with Adam, for small networks where candle's per-operation cost is the whole cost.
//! - **Kernels** ([`kernels`], [`dense`], `simd`): the activations, the matrix–vector products,
//!   the batched layer with its AVX-512 / AVX2 intrinsics, and [`kernels::simd_dispatch!`],
//!   which compiles a forward pass three times and picks one at run time.
//!
//! Why not run the networks with candle on the realtime path: a policy ticks on the realtime
//! thread, where an allocation can take the allocator's lock or page in memory at the worst
//! moment. candle allocates a fresh tensor for every operation (a matmul, a bias add, each
//! gate's sigmoid) and keeps the graph's bookkeeping on the heap, so one LSTM step is dozens of
//! allocations and as many dispatches. The engines instead allocate every buffer in their
//! constructor; after it, a forward pass only reads the weights and writes into those buffers
//! and the caller's output slice (the realtime test's counting allocator checks the H₂Arm
//! policy's), and their call errors ([`ShapeError`]) are `Copy`. Every build of a forward pass
//! (AVX-512, AVX2 + FMA, portable) does the same operations in the same order and gives the
//! same bits, so a deterministic run repeats on every machine.
//!
//! [`mod@reference`] holds candle-nn's own layers over the same files: the reference the
//! engines are tested against and the baseline the `inference` bench races.
//! `docs/inference.md` has the export recipe from PyTorch and the measured times.

pub mod backprop;
pub mod conv;
pub mod dense;
pub mod energy;
pub mod gru;
pub mod kernels;
pub mod lstm;
pub mod mlp;
pub mod reference;
#[cfg(target_arch = "x86_64")]
mod simd;
pub mod tensors;
pub mod train;
pub mod weights;

pub use conv::{ConvInference, ConvNet, ConvSpec};
pub use gru::{GruInference, GruNet, GruSpec, Real};
pub use kernels::Activation;
pub use lstm::{LstmInference, LstmNet, LstmSpec, LstmState};
pub use mlp::{Mlp, MlpInference, MlpNet, MlpSpec};
pub use reference::{CandleGruStack, CandleLstm, CandleMlp};
pub use tensors::{TensorError, TensorFile};
pub use train::Trainable;
pub use weights::{Affine, Architecture, Normalisation, ScaleForm, Weights, WeightsError};

/// Why a call was refused: an input or output slice of the wrong length. Checked before any
/// work, so a refused call leaves the engine's state as it was.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ShapeError {
    /// One input vector of the wrong length.
    #[error("input of {got} values, expected {expected}")]
    Input {
        /// The network's input size.
        expected: usize,
        /// The slice's length.
        got: usize,
    },
    /// A sequence whose length is not a whole number of input vectors.
    #[error("sequence of {got} values is not a whole number of {input}-value steps")]
    Sequence {
        /// The network's input size.
        input: usize,
        /// The slice's length.
        got: usize,
    },
    /// An output slice of the wrong length.
    #[error("output slice of {got} values, expected {expected}")]
    Output {
        /// The network's output size.
        expected: usize,
        /// The slice's length.
        got: usize,
    },
}

/// PyTorch's tensor names and shapes for a stack of recurrent layers under `prefix` (`nn.GRU`
/// has 3 gates, `nn.LSTM` 4) followed by a linear `head`, for `[input, hidden, layers, output]`:
/// the order the training networks draw them in.
fn recurrent_shapes(prefix: &str, gates: usize, sizes: [usize; 4]) -> Vec<(String, Vec<usize>)> {
    let [input, h, layers, output] = sizes;
    let mut v = Vec::with_capacity(4 * layers + 2);
    for k in 0..layers {
        let from = if k == 0 { input } else { h };
        v.push((format!("{prefix}.weight_ih_l{k}"), vec![gates * h, from]));
        v.push((format!("{prefix}.weight_hh_l{k}"), vec![gates * h, h]));
        v.push((format!("{prefix}.bias_ih_l{k}"), vec![gates * h]));
        v.push((format!("{prefix}.bias_hh_l{k}"), vec![gates * h]));
    }
    v.push(("head.weight".into(), vec![output, h]));
    v.push(("head.bias".into(), vec![output]));
    v
}

/// `got` equals `want` within 1e-5, relative to `max(1, |want|)` (the engines' tests).
#[cfg(test)]
pub(crate) fn assert_close(got: &[f32], want: &[f32], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= 1e-5 * w.abs().max(1.0),
            "{what} output {k}: {g} vs {w}"
        );
    }
}
