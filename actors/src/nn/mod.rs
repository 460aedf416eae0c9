//! Allocation-free inference for the policy networks PyTorch and candle train: stacked LSTM
//! ([`LstmInference`]) and multilayer perceptrons ([`MlpInference`]); the stacked GRU of the
//! H₂Arm study is [`crate::h2arm::gru::GruInference`], in the same style.
//!
//! Why not run the policy with candle: a policy ticks on the realtime thread, where an
//! allocation can take the allocator's lock or page in memory at the worst moment. candle
//! allocates a fresh tensor for every operation (a matmul, a bias add, each gate's sigmoid) and
//! keeps the graph's bookkeeping on the heap, so one LSTM step is dozens of allocations and as
//! many dispatches. These engines instead allocate every buffer in their constructor; after it,
//! `forward`/`step` only read the weights and write into those buffers and the caller's output
//! slice. There is no `Vec` construction, `collect`, `clone` or formatting on their path (checked
//! by reading: the test binaries of this crate do not install a counting allocator; another test
//! binary owns that), and their errors ([`ShapeError`]) are `Copy`.
//!
//! How they are fast: each weight matrix is stored once at load, rows padded with zeros to a
//! multiple of 16 floats, so the matrix–vector products run over whole SIMD chunks four rows at a
//! time ([`kernels`]); the activations use the shared branch-free [`crate::fastmath::exp`]; and
//! each `forward` is compiled three times (AVX-512, AVX2+FMA, portable) and picked at run time,
//! as `GruInference` does. The three builds do the same operations in the same order and give
//! the same bits.
//!
//! Weights are read from safetensors with PyTorch's names ([`tensors`]), so a file written by
//! `safetensors.torch.save_file(module.state_dict())` or by candle loads as is; [`mod@reference`]
//! holds candle implementations of the same networks, which the tests compare against and the
//! `inference` bench races. `docs/inference.md` has the export recipe and the measured times.
//!
//! Map:
//! - [`tensors`]: the checked safetensors reader and its error.
//! - [`lstm`]: [`LstmSpec`], [`LstmInference`] (whole sequences and streaming steps).
//! - [`mlp`]: [`MlpSpec`], [`Activation`], [`MlpInference`].
//! - [`mod@reference`]: the candle networks and random weights written with candle.
//! - [`kernels`]: the padded matrix and activations they share.

pub mod kernels;
pub mod lstm;
pub mod mlp;
pub mod reference;
pub mod tensors;

pub use lstm::{LstmInference, LstmSpec};
pub use mlp::{Activation, MlpInference, MlpSpec};
pub use reference::{CandleGruStack, CandleLstm, CandleMlp};
pub use tensors::{TensorError, TensorFile};

/// Why weights could not be loaded into an engine.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The sizes asked for make no network (a zero size, no layer).
    #[error("invalid network spec: {0}")]
    Spec(&'static str),
    /// The file, or one of its tensors, does not fit the spec.
    #[error(transparent)]
    Tensor(#[from] TensorError),
}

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
