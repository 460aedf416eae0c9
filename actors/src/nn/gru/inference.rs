//! [`GruInference`]: a policy's forward pass in plain `f32` loops over preallocated buffers —
//! no allocation after loading — compiled for AVX-512, AVX2 + FMA and any x86-64 with the same
//! bits ([`simd_dispatch!`]). A window's first `l − 1` steps can be computed ahead
//! ([`GruInference::prepare_next`]), after the previous action is out, so that a decision runs
//! only its last step.

use std::collections::HashMap;

use super::super::ShapeError;
use super::super::kernels::{dot, matvec, sigmoid, simd_dispatch, tanh};
use super::super::weights::{Normalisation, WeightsError, tensor};
use super::{GruSpec, Real};

struct Layer {
    input: usize,
    w_ih: Vec<f32>,
    w_hh: Vec<f32>,
    b_ih: Vec<f32>,
    b_hh: Vec<f32>,
}

/// Allocation-free inference of a [`GruSpec`] over checked weights.
pub struct GruInference {
    spec: GruSpec,
    layers: Vec<Layer>,
    head_w: Vec<f32>,
    head_b: Vec<f32>,
    norm: Normalisation,
    /// The head's outputs in network units.
    y: Vec<f32>,
    seq_a: Vec<f32>,
    seq_b: Vec<f32>,
    gi: Vec<f32>,
    gh: Vec<f32>,
    h: Vec<f32>,
    ahead: Ahead,
}

/// The next decision's first `l − 1` steps, done ahead ([`GruInference::prepare_next`]).
///
/// With `h = 0` at the start of every window, a window's state after its first `l − 1` steps
/// depends only on those inputs, which the previous decision already had. What is kept is a
/// pure function of the weights and of `inputs`, so it is used exactly when the new window
/// starts with the same input bits, and never goes stale.
struct Ahead {
    ready: bool,
    /// The normalised inputs it was computed from, `(l − 1) × 3`.
    inputs: Vec<f32>,
    /// Per layer, the hidden state after those steps (`hidden` each).
    h: Vec<f32>,
    /// Per layer, the last step's recurrent projection `b_hh + W_hh h` (`3 hidden` each).
    gh: Vec<f32>,
}

/// What a pass over the layers computes.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// A decision: the window (only its last step when [`Ahead`] holds the rest), then the
    /// head.
    Window,
    /// The first `l − 1` steps of the next window, into [`Ahead`].
    Ahead,
}

impl GruInference {
    /// An engine for `spec` over the named `tensors` ([`GruSpec::tensor_shapes`]) and the
    /// normalisation `norm` (of `input` and `output` axes).
    pub fn new(
        spec: &GruSpec,
        tensors: &HashMap<String, Vec<f32>>,
        norm: Normalisation,
    ) -> Result<Self, WeightsError> {
        WeightsError::require(
            [
                spec.input,
                spec.hidden,
                spec.layers,
                spec.output,
                spec.window,
            ]
            .iter()
            .all(|n| *n > 0),
            "GRU input, hidden, layers, output and window must all be at least 1",
        )?;
        WeightsError::require(
            norm.input.len() == spec.input && norm.output.len() == spec.output,
            "the normalisation's axes are not the GRU's inputs and outputs",
        )?;
        let h = spec.hidden;
        let get = |name: String, len: usize| tensor(tensors, &name, len).map(<[f32]>::to_vec);
        let layers = (0..spec.layers)
            .map(|k| {
                let input = if k == 0 { spec.input } else { h };
                Ok(Layer {
                    input,
                    w_ih: get(format!("gru.weight_ih_l{k}"), 3 * h * input)?,
                    w_hh: get(format!("gru.weight_hh_l{k}"), 3 * h * h)?,
                    b_ih: get(format!("gru.bias_ih_l{k}"), 3 * h)?,
                    b_hh: get(format!("gru.bias_hh_l{k}"), 3 * h)?,
                })
            })
            .collect::<Result<Vec<_>, WeightsError>>()?;
        let (l, width) = (spec.window, h.max(spec.input));
        Ok(Self {
            spec: *spec,
            layers,
            head_w: get("head.weight".into(), spec.output * h)?,
            head_b: get("head.bias".into(), spec.output)?,
            norm,
            y: vec![0.0; spec.output],
            seq_a: vec![0.0; l * width],
            seq_b: vec![0.0; l * width],
            gi: vec![0.0; l * 3 * h],
            gh: vec![0.0; 3 * h],
            h: vec![0.0; h],
            ahead: Ahead {
                ready: false,
                inputs: vec![0.0; (l - 1) * spec.input],
                h: vec![0.0; spec.layers * h],
                gh: vec![0.0; spec.layers * 3 * h],
            },
        })
    }

    /// The sizes this engine runs.
    pub fn spec(&self) -> &GruSpec {
        &self.spec
    }

    /// Runs the window `window` (oldest first, up to `l` input vectors of raw values; a
    /// shorter one is run as it is) and writes the outputs (raw units) into `out`.
    ///
    /// When [`prepare_next`](Self::prepare_next) was given this window's first `l − 1` inputs,
    /// only the last step is left to compute (a fifth of the weights for a 5-layer GRU); the
    /// output has the same bits either way. A call with vectors or an output of the wrong
    /// length is refused before any work.
    pub fn forward<T: Real, const N: usize>(
        &mut self,
        window: &[[T; N]],
        out: &mut [T],
    ) -> Result<(), ShapeError> {
        self.check::<N>()?;
        if out.len() != self.spec.output {
            return Err(ShapeError::Output {
                expected: self.spec.output,
                got: out.len(),
            });
        }
        let steps = self.normalise(window, self.spec.window);
        self.run(Pass::Window, steps);
        for (o, slot) in out.iter_mut().enumerate() {
            *slot = T::from_f32(self.norm.output.from_network(o, self.y[o]));
        }
        Ok(())
    }

    /// Computes the first `l − 1` steps of the next window ahead of it: `known` are the
    /// inputs that will be its oldest (`window[1..]` after a decision). Call it after the
    /// action is sent, so that the next [`forward`](Self::forward) has only its last step
    /// left. Allocation-free like `forward`.
    pub fn prepare_next<T: Real, const N: usize>(
        &mut self,
        known: &[[T; N]],
    ) -> Result<(), ShapeError> {
        self.check::<N>()?;
        let steps = self.normalise(known, self.spec.window - 1);
        self.run(Pass::Ahead, steps);
        Ok(())
    }

    fn check<const N: usize>(&self) -> Result<(), ShapeError> {
        if N != self.spec.input {
            return Err(ShapeError::Input {
                expected: self.spec.input,
                got: N,
            });
        }
        Ok(())
    }

    /// The first `max` vectors of `window` in network units into `seq_a`; how many.
    fn normalise<T: Real, const N: usize>(&mut self, window: &[[T; N]], max: usize) -> usize {
        let steps = window.len().min(max);
        for (t, e) in window.iter().take(steps).enumerate() {
            for (k, v) in e.iter().enumerate() {
                self.seq_a[t * N + k] = self.norm.input.to_network(k, v.to_f32());
            }
        }
        steps
    }

    simd_dispatch! {
        fn run(&mut self, pass: Pass, steps: usize) via run_avx512, run_avx2 => run_portable
    }

    /// The layers over the `steps` inputs normalised into `seq_a`, then (for a window) the
    /// head into `y`.
    #[inline(always)]
    fn run_portable(&mut self, pass: Pass, steps: usize) {
        let (l, n) = (self.spec.window, self.spec.input);
        match pass {
            Pass::Ahead => {
                self.ahead.ready = steps + 1 == l;
                if self.ahead.ready {
                    self.ahead.inputs.copy_from_slice(&self.seq_a[..steps * n]);
                    self.layers_ahead(steps);
                }
                return;
            }
            Pass::Window if steps == l && self.ahead.ready && self.prepared_for_this_window() => {
                // The last step's input goes first, as a one-step sequence.
                self.seq_a.copy_within((l - 1) * n..l * n, 0);
                self.layers_last_step();
            }
            Pass::Window => self.layers_window(steps),
        }
        let hd = self.spec.hidden;
        for (o, y) in self.y.iter_mut().enumerate() {
            let row = &self.head_w[o * hd..(o + 1) * hd];
            *y = self.head_b[o] + dot(row, &self.h);
        }
    }

    /// Whether what was prepared ahead is for the window in `seq_a`: the same input bits.
    #[inline(always)]
    fn prepared_for_this_window(&self) -> bool {
        let known = &self.seq_a[..self.ahead.inputs.len()];
        known
            .iter()
            .zip(&self.ahead.inputs)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    }

    /// Every layer over `steps` inputs in `seq_a` from `h = 0`; leaves the top layer's last
    /// state in `h`.
    #[inline(always)]
    fn layers_window(&mut self, steps: usize) {
        for k in 0..self.layers.len() {
            self.layer_over_window(k, steps);
        }
    }

    /// Layer `k` over `steps` inputs in `seq_a` from `h = 0`: its outputs become the next
    /// layer's inputs in `seq_a`, its last state stays in `h`.
    #[inline(always)]
    fn layer_over_window(&mut self, k: usize, steps: usize) {
        layer_steps(
            &self.layers[k],
            steps,
            &self.seq_a,
            &mut self.seq_b,
            &mut self.gi,
            &mut self.gh,
            &mut self.h,
        );
        std::mem::swap(&mut self.seq_a, &mut self.seq_b);
    }

    /// The window's first `steps` (= `l − 1`) inputs, as [`layers_window`](Self::layers_window),
    /// keeping per layer the state and the next step's recurrent projection in [`Ahead`].
    #[inline(always)]
    fn layers_ahead(&mut self, steps: usize) {
        let (hd, g) = (self.spec.hidden, 3 * self.spec.hidden);
        for k in 0..self.layers.len() {
            self.layer_over_window(k, steps);
            let layer = &self.layers[k];
            self.ahead.h[k * hd..(k + 1) * hd].copy_from_slice(&self.h);
            let gh = &mut self.ahead.gh[k * g..(k + 1) * g];
            if steps == 0 {
                gh.copy_from_slice(&layer.b_hh);
            } else {
                matvec(&layer.w_hh, &layer.b_hh, &self.h, gh);
            }
        }
    }

    /// Only the window's last step (its input first in `seq_a`), from [`Ahead`].
    #[inline(always)]
    fn layers_last_step(&mut self) {
        let (hd, g) = (self.spec.hidden, 3 * self.spec.hidden);
        for (k, layer) in self.layers.iter().enumerate() {
            input_projections(layer, 1, &self.seq_a, &mut self.gi);
            self.h.copy_from_slice(&self.ahead.h[k * hd..(k + 1) * hd]);
            gates(
                &self.gi[..g],
                &self.ahead.gh[k * g..(k + 1) * g],
                &mut self.h,
            );
            self.seq_b[..hd].copy_from_slice(&self.h);
            std::mem::swap(&mut self.seq_a, &mut self.seq_b);
        }
    }
}

/// One layer over the first `steps` inputs of `seq_in` from `h = 0`: its outputs go to
/// `seq_out`, its last state stays in `h`.
#[inline(always)]
fn layer_steps(
    layer: &Layer,
    steps: usize,
    seq_in: &[f32],
    seq_out: &mut [f32],
    gi: &mut [f32],
    gh: &mut [f32],
    h: &mut [f32],
) {
    let (hd, g) = (h.len(), gh.len());
    input_projections(layer, steps, seq_in, gi);
    h.iter_mut().for_each(|v| *v = 0.0);
    for t in 0..steps {
        if t == 0 {
            // h = 0: the recurrent projection is its bias alone.
            gh.copy_from_slice(&layer.b_hh);
        } else {
            matvec(&layer.w_hh, &layer.b_hh, h, gh);
        }
        gates(&gi[t * g..(t + 1) * g], gh, h);
        seq_out[t * hd..(t + 1) * hd].copy_from_slice(h);
    }
}

/// `gi[t]` = `b_ih + W_ih x_t` for the first `steps` inputs of `seq`, in one pass over the
/// weights (a large model is memory-bound: each weight row is read once, for all steps, while
/// it is in L1).
#[inline(always)]
fn input_projections(layer: &Layer, steps: usize, seq: &[f32], gi: &mut [f32]) {
    let n = layer.input;
    let g = layer.b_ih.len();
    for (i, row) in layer.w_ih.chunks_exact(n).enumerate().take(g) {
        for t in 0..steps {
            gi[t * g + i] = layer.b_ih[i] + dot(row, &seq[t * n..(t + 1) * n]);
        }
    }
}

/// One GRU step's gates (r, z, n) from the input projection `gi` and the recurrent projection
/// `gh`; updates the state `h`.
#[inline(always)]
fn gates(gi: &[f32], gh: &[f32], h: &mut [f32]) {
    let hd = h.len();
    let (gi_r, rest) = gi.split_at(hd);
    let (gi_z, gi_n) = rest.split_at(hd);
    let (gh_r, rest) = gh.split_at(hd);
    let (gh_z, gh_n) = rest.split_at(hd);
    for j in 0..hd {
        let r = sigmoid(gi_r[j] + gh_r[j]);
        let z = sigmoid(gi_z[j] + gh_z[j]);
        let n = tanh(gi_n[j] + r * gh_n[j]);
        h[j] = (1.0 - z) * n + z * h[j];
    }
}

#[cfg(test)]
mod tests {
    use super::super::GruNet;
    use super::*;
    use crate::nn::Trainable;
    use crate::nn::weights::{Affine, ScaleForm};
    use candle_core::{Device, Tensor};
    use rand::SeedableRng;

    /// A small GRU (2 × 8, 3 inputs, window 3) with `output` outputs.
    fn spec(output: usize) -> GruSpec {
        GruSpec {
            input: 3,
            hidden: 8,
            layers: 2,
            output,
            window: 3,
        }
    }

    fn identity(spec: &GruSpec) -> Normalisation {
        Normalisation {
            input: Affine::identity(spec.input, ScaleForm::Gain),
            output: Affine::identity(spec.output, ScaleForm::Spread),
        }
    }

    /// A fresh network of `spec` and its engine.
    fn engine(spec: &GruSpec, seed: u64, norm: &Normalisation) -> (GruNet, GruInference) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let net = GruNet::new(spec, &mut rng, norm).expect("net");
        let engine = GruInference::new(spec, &net.tensors().expect("tensors"), norm.clone())
            .expect("engine");
        (net, engine)
    }

    #[test]
    fn plain_inference_equals_candle_forward() {
        let spec = spec(7);
        let norm = Normalisation {
            input: Affine {
                offset: vec![0.01, -0.02, 0.1],
                scale: vec![10.0, 12.0, 8.0],
                form: ScaleForm::Gain,
            },
            output: Affine {
                offset: vec![0.5; 7],
                scale: vec![2.0; 7],
                form: ScaleForm::Spread,
            },
        };
        let (net, mut engine) = engine(&spec, 1, &norm);
        let errors = [[0.1, -0.05, 0.12], [0.08, -0.04, 0.1], [0.06, -0.03, 0.09]];
        let x = Tensor::from_vec(
            errors
                .iter()
                .flatten()
                .map(|v| *v as f32)
                .collect::<Vec<_>>(),
            (1, 3, 3),
            &Device::Cpu,
        )
        .expect("x");
        let want = net
            .forward(&x)
            .expect("forward")
            .flatten_all()
            .expect("flat")
            .to_vec1::<f32>()
            .expect("vec");
        let mut got = [0.0; 7];
        engine.forward(&errors, &mut got).expect("forward");
        // The build this CPU selects (AVX-512, AVX2) computes the portable build's bits.
        let steps = engine.normalise(&errors, 3);
        engine.run_portable(Pass::Window, steps);
        let portable: [f64; 7] =
            std::array::from_fn(|o| f64::from(engine.norm.output.from_network(o, engine.y[o])));
        assert_eq!(got.map(f64::to_bits), portable.map(f64::to_bits));
        for k in 0..7 {
            assert!(
                (got[k] - f64::from(want[k])).abs() < 1e-5,
                "output {k}: {} vs {}",
                got[k],
                want[k]
            );
        }
    }

    #[test]
    fn a_window_prepared_ahead_gives_the_bits_of_the_whole_window() {
        for regressor in [1, 2, 3, 5] {
            let spec = GruSpec {
                window: regressor,
                ..spec(7)
            };
            let (_, mut whole) = engine(&spec, 3, &identity(&spec));
            let (_, mut ahead) = engine(&spec, 3, &identity(&spec));
            let mut window = vec![[0.1, -0.05, 0.12]; regressor];
            for step in 0..12 {
                let (mut want, mut got) = ([0.0; 7], [0.0; 7]);
                whole.forward(&window, &mut want).expect("forward");
                ahead.forward(&window, &mut got).expect("forward");
                assert_eq!(
                    got.map(f64::to_bits),
                    want.map(f64::to_bits),
                    "l {regressor}"
                );
                // Every third step the prepared window is the wrong one: it must not be used.
                let next = [0.1 - 0.01 * step as f64, -0.05, 0.12 - 0.005 * step as f64];
                window.rotate_left(1);
                window[regressor - 1] = next;
                if step % 3 == 2 {
                    ahead
                        .prepare_next(&[[0.3, 0.3, 0.3]; 4][..regressor - 1])
                        .expect("prepare");
                } else {
                    ahead.prepare_next(&window[1..]).expect("prepare");
                }
            }
        }
    }

    #[test]
    fn the_prepared_steps_are_what_the_next_decision_runs_on() {
        let spec = spec(7);
        let (_, mut engine) = engine(&spec, 4, &identity(&spec));
        let (_, mut fresh_engine) = engine_again(&spec);
        let window = [[0.1, -0.05, 0.12], [0.09, -0.04, 0.11], [0.08, -0.03, 0.1]];
        let mut want = [0.0; 7];
        engine.forward(&window, &mut want).expect("forward");
        engine.prepare_next(&window[1..]).expect("prepare");
        let next = [window[1], window[2], [0.07, -0.02, 0.09]];
        let mut fresh = [0.0; 7];
        engine.forward(&next, &mut fresh).expect("forward");
        // Spoil what was prepared: a decision that reads it changes, one that does not, not.
        engine.prepare_next(&next[1..]).expect("prepare");
        engine.ahead.gh.iter_mut().for_each(|v| *v = 0.0);
        let mut spoiled = [0.0; 7];
        let last = [next[1], next[2], [0.06, -0.01, 0.08]];
        engine.forward(&last, &mut spoiled).expect("forward");
        let mut clean = [0.0; 7];
        fresh_engine.forward(&last, &mut clean).expect("forward");
        assert_ne!(spoiled, clean);
        let mut other = [0.0; 7];
        engine.forward(&window, &mut other).expect("forward");
        assert_eq!(other.map(f64::to_bits), want.map(f64::to_bits));
        assert_ne!(fresh, want);
    }

    /// The engine of [`the_prepared_steps_are_what_the_next_decision_runs_on`], built anew.
    fn engine_again(spec: &GruSpec) -> (GruNet, GruInference) {
        engine(spec, 4, &identity(spec))
    }

    #[test]
    fn wrong_sizes_are_refused_before_any_work() {
        let spec = spec(2);
        let (net, mut engine) = engine(&spec, 5, &identity(&spec));
        let window = [[0.1, 0.2, 0.3]; 3];
        let mut out = [0.0; 2];
        engine.forward(&window, &mut out).expect("forward");
        let before = out;
        assert_eq!(
            engine.forward(&[[0.1f64, 0.2]; 3], &mut out),
            Err(ShapeError::Input {
                expected: 3,
                got: 2
            })
        );
        assert_eq!(
            engine.forward(&window, &mut [0.0; 3]),
            Err(ShapeError::Output {
                expected: 2,
                got: 3
            })
        );
        assert!(engine.prepare_next(&[[0.0f32; 4]; 2]).is_err());
        engine.forward(&window, &mut out).expect("forward");
        assert_eq!(out, before);
        let mut tensors = net.tensors().expect("tensors");
        tensors.get_mut("gru.bias_hh_l1").expect("bias").pop();
        assert!(matches!(
            GruInference::new(&spec, &tensors, identity(&spec)),
            Err(WeightsError::Tensor(crate::nn::TensorError::Shape { name, .. }))
                if name == "gru.bias_hh_l1"
        ));
        let wrong_norm = identity(&GruSpec { output: 3, ..spec });
        assert!(matches!(
            GruInference::new(&spec, &net.tensors().expect("tensors"), wrong_norm),
            Err(WeightsError::Spec(_))
        ));
    }
}
