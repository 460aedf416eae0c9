//! [`GruInference`]: the policy's forward pass in plain `f32` loops over preallocated buffers —
//! no allocation after loading — compiled for AVX-512, AVX2 + FMA and any x86-64 with the same
//! bits. A window's first `l − 1` steps can be computed ahead ([`GruInference::prepare_next`]),
//! after the previous action is out, so that a decision runs only its last step.

use super::{ModelSpec, Weights};

struct Layer {
    input: usize,
    w_ih: Vec<f32>,
    w_hh: Vec<f32>,
    b_ih: Vec<f32>,
    b_hh: Vec<f32>,
}

/// Allocation-free inference over loaded [`Weights`].
pub struct GruInference {
    spec: ModelSpec,
    layers: Vec<Layer>,
    head_w: Vec<f32>,
    head_b: Vec<f32>,
    input_offset: [f32; 3],
    input_scale: [f32; 3],
    output_scale: Vec<f32>,
    output_offset: Vec<f32>,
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

fn take(w: &mut Weights, name: &str) -> Vec<f32> {
    w.tensors.remove(name).unwrap_or_default()
}

impl GruInference {
    /// An engine for `spec` over checked weights.
    pub fn new(spec: &ModelSpec, mut w: Weights) -> Self {
        let h = spec.hidden;
        let layers = (0..spec.layers)
            .map(|k| Layer {
                input: if k == 0 { 3 } else { h },
                w_ih: take(&mut w, &format!("gru.weight_ih_l{k}")),
                w_hh: take(&mut w, &format!("gru.weight_hh_l{k}")),
                b_ih: take(&mut w, &format!("gru.bias_ih_l{k}")),
                b_hh: take(&mut w, &format!("gru.bias_hh_l{k}")),
            })
            .collect();
        let s = take(&mut w, "norm.input_scale");
        let o = take(&mut w, "norm.input_offset");
        Self {
            input_offset: [o[0], o[1], o[2]],
            spec: spec.clone(),
            layers,
            head_w: take(&mut w, "head.weight"),
            head_b: take(&mut w, "head.bias"),
            input_scale: [s[0], s[1], s[2]],
            output_scale: take(&mut w, "norm.output_scale"),
            output_offset: take(&mut w, "norm.output_offset"),
            seq_a: vec![0.0; spec.regressor * h.max(3)],
            seq_b: vec![0.0; spec.regressor * h.max(3)],
            gi: vec![0.0; spec.regressor * 3 * h],
            gh: vec![0.0; 3 * h],
            h: vec![0.0; h],
            ahead: Ahead {
                ready: false,
                inputs: vec![0.0; spec.regressor.saturating_sub(1) * 3],
                h: vec![0.0; spec.layers * h],
                gh: vec![0.0; spec.layers * 3 * h],
            },
        }
    }

    /// The model this engine runs.
    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// Runs the regressor `errors` (oldest first, `spec.regressor` of them, metres) and writes
    /// the output (physical units) into `out`.
    ///
    /// When [`prepare_next`](Self::prepare_next) was given this window's first `l − 1` errors,
    /// only the last step is left to compute (a fifth of the weights for MDL); the output has
    /// the same bits either way.
    pub fn forward(&mut self, errors: &[[f64; 3]], out: &mut [f64]) {
        self.dispatch(Pass::Window, errors, out);
    }

    /// Computes the first `l − 1` steps of the next window ahead of it: `known` are the
    /// errors that will be its oldest (`regressor[1..]` after a decision). Call it after the
    /// action is sent, so that the next [`forward`](Self::forward) has only its last step
    /// left. Allocation-free like `forward`.
    pub fn prepare_next(&mut self, known: &[[f64; 3]]) {
        self.dispatch(Pass::Ahead, known, &mut []);
    }

    fn dispatch(&mut self, pass: Pass, errors: &[[f64; 3]], out: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has the features the function is compiled for.
                unsafe { self.run_avx512(pass, errors, out) };
                return;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU has the features the function is compiled for.
                unsafe { self.run_avx2(pass, errors, out) };
                return;
            }
        }
        self.run_portable(pass, errors, out);
    }

    /// [`run_portable`](Self::run_portable) compiled for AVX-512 (wider loads; the same
    /// operations in the same order, so the same bits: Rust never fuses a multiply and an add
    /// by itself).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn run_avx512(&mut self, pass: Pass, errors: &[[f64; 3]], out: &mut [f64]) {
        self.run_portable(pass, errors, out);
    }

    /// [`run_portable`](Self::run_portable) compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn run_avx2(&mut self, pass: Pass, errors: &[[f64; 3]], out: &mut [f64]) {
        self.run_portable(pass, errors, out);
    }

    #[cfg(test)]
    fn forward_portable(&mut self, errors: &[[f64; 3]], out: &mut [f64]) {
        self.run_portable(Pass::Window, errors, out);
    }

    #[inline(always)]
    fn run_portable(&mut self, pass: Pass, errors: &[[f64; 3]], out: &mut [f64]) {
        let l = self.spec.regressor;
        let steps = match pass {
            Pass::Ahead => errors.len().min(l.saturating_sub(1)),
            Pass::Window => errors.len().min(l),
        };
        for (t, e) in errors.iter().take(steps).enumerate() {
            for k in 0..3 {
                self.seq_a[t * 3 + k] = (e[k] as f32 - self.input_offset[k]) * self.input_scale[k];
            }
        }
        match pass {
            Pass::Ahead => {
                self.ahead.ready = steps + 1 == l;
                if self.ahead.ready {
                    self.ahead.inputs.copy_from_slice(&self.seq_a[..steps * 3]);
                    self.layers_ahead(steps);
                }
                return;
            }
            Pass::Window if steps == l && self.ahead.ready && self.prepared_for_this_window() => {
                // The last step's input goes first, as a one-step sequence.
                self.seq_a.copy_within((l - 1) * 3..l * 3, 0);
                self.layers_last_step();
            }
            Pass::Window => self.layers_window(steps),
        }
        let hd = self.spec.hidden;
        for (o, slot) in out.iter_mut().enumerate().take(self.head_b.len()) {
            let row = &self.head_w[o * hd..(o + 1) * hd];
            let y = self.head_b[o] + dot(row, &self.h);
            *slot = f64::from(y * self.output_scale[o] + self.output_offset[o]);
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
        for layer in &self.layers {
            layer_steps(
                layer,
                steps,
                &self.seq_a,
                &mut self.seq_b,
                &mut self.gi,
                &mut self.gh,
                &mut self.h,
            );
            std::mem::swap(&mut self.seq_a, &mut self.seq_b);
        }
    }

    /// The window's first `steps` (= `l − 1`) inputs, as [`layers_window`](Self::layers_window),
    /// keeping per layer the state and the next step's recurrent projection in [`Ahead`].
    #[inline(always)]
    fn layers_ahead(&mut self, steps: usize) {
        let (hd, g) = (self.spec.hidden, 3 * self.spec.hidden);
        for (k, layer) in self.layers.iter().enumerate() {
            layer_steps(
                layer,
                steps,
                &self.seq_a,
                &mut self.seq_b,
                &mut self.gi,
                &mut self.gh,
                &mut self.h,
            );
            self.ahead.h[k * hd..(k + 1) * hd].copy_from_slice(&self.h);
            let gh = &mut self.ahead.gh[k * g..(k + 1) * g];
            if steps == 0 {
                gh.copy_from_slice(&layer.b_hh);
            } else {
                matvec(&layer.w_hh, &layer.b_hh, &self.h, gh);
            }
            std::mem::swap(&mut self.seq_a, &mut self.seq_b);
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
        let r = sigmoid_f(gi_r[j] + gh_r[j]);
        let z = sigmoid_f(gi_z[j] + gh_z[j]);
        let n = tanh_f(gi_n[j] + r * gh_n[j]);
        h[j] = (1.0 - z) * n + z * h[j];
    }
}

#[inline(always)]
fn sigmoid_f(x: f32) -> f32 {
    1.0 / (1.0 + crate::fastmath::exp(-x))
}

#[inline(always)]
fn tanh_f(x: f32) -> f32 {
    2.0 * sigmoid_f(2.0 * x) - 1.0
}

#[inline(always)]
fn matvec(w: &[f32], b: &[f32], x: &[f32], out: &mut [f32]) {
    let n = x.len();
    for (i, o) in out.iter_mut().enumerate() {
        *o = b[i] + dot(&w[i * n..(i + 1) * n], x);
    }
}

/// A dot product with eight independent accumulators over fixed-size chunks, which the compiler
/// turns into SIMD (no bounds checks, no serial dependency).
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let (ca, ta) = a.as_chunks::<8>();
    let (cb, tb) = b.as_chunks::<8>();
    let mut acc = [0.0f32; 8];
    for (x, y) in ca.iter().zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let tail: f32 = ta.iter().zip(tb).map(|(x, y)| x * y).sum();
    acc.iter().sum::<f32>() + tail
}

#[cfg(test)]
mod tests {
    use super::super::tests::spec;
    use super::super::{CandleGru, Normalisation, OutputKind};
    use super::*;
    use candle_core::{Device, Tensor};
    use rand::SeedableRng;

    #[test]
    fn gates_are_accurate() {
        for i in -8000..8000 {
            let x = i as f32 * 0.01;
            assert!((tanh_f(x) - x.tanh()).abs() < 1e-6, "tanh({x})");
            let sigmoid = 1.0 / (1.0 + (-x).exp());
            assert!((sigmoid_f(x) - sigmoid).abs() < 1e-6, "sigmoid({x})");
        }
    }

    #[test]
    fn plain_inference_equals_candle_forward() {
        let spec = spec(OutputKind::Motor);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let norm = Normalisation {
            input_offset: [0.01, -0.02, 0.1],
            input_scale: [10.0, 12.0, 8.0],
            output_scale: vec![2.0; 7],
            output_offset: vec![0.5; 7],
        };
        let net = CandleGru::new(&spec, &mut rng, &norm).expect("net");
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
        let mut engine = GruInference::new(&spec, net.weights(1).expect("weights"));
        let mut got = [0.0; 7];
        engine.forward(&errors, &mut got);
        // The build this CPU selects (AVX-512, AVX2) computes the portable build's bits.
        let mut portable = [0.0; 7];
        engine.forward_portable(&errors, &mut portable);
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
            let spec = ModelSpec {
                regressor,
                ..spec(OutputKind::Motor)
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            let net = CandleGru::new(&spec, &mut rng, &Normalisation::identity(7)).expect("net");
            let weights = net.weights(1).expect("weights");
            let mut whole = GruInference::new(&spec, weights.clone());
            let mut ahead = GruInference::new(&spec, weights);
            let mut window = vec![[0.1, -0.05, 0.12]; regressor];
            for step in 0..12 {
                let (mut want, mut got) = ([0.0; 7], [0.0; 7]);
                whole.forward(&window, &mut want);
                ahead.forward(&window, &mut got);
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
                    ahead.prepare_next(&[[0.3, 0.3, 0.3]; 4][..regressor - 1]);
                } else {
                    ahead.prepare_next(&window[1..]);
                }
            }
        }
    }

    #[test]
    fn the_prepared_steps_are_what_the_next_decision_runs_on() {
        let spec = spec(OutputKind::Motor);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let net = CandleGru::new(&spec, &mut rng, &Normalisation::identity(7)).expect("net");
        let mut engine = GruInference::new(&spec, net.weights(1).expect("weights"));
        let window = [[0.1, -0.05, 0.12], [0.09, -0.04, 0.11], [0.08, -0.03, 0.1]];
        let mut want = [0.0; 7];
        engine.forward(&window, &mut want);
        engine.prepare_next(&window[1..]);
        let next = [window[1], window[2], [0.07, -0.02, 0.09]];
        let mut fresh = [0.0; 7];
        engine.forward(&next, &mut fresh);
        // Spoil what was prepared: a decision that reads it changes, one that does not, not.
        engine.prepare_next(&next[1..]);
        engine.ahead.gh.iter_mut().for_each(|v| *v = 0.0);
        let mut spoiled = [0.0; 7];
        engine.forward(&[next[1], next[2], [0.06, -0.01, 0.08]], &mut spoiled);
        let mut clean = [0.0; 7];
        GruInference::new(&spec, net.weights(1).expect("weights"))
            .forward(&[next[1], next[2], [0.06, -0.01, 0.08]], &mut clean);
        assert_ne!(spoiled, clean);
        let mut other = [0.0; 7];
        engine.forward(&window, &mut other);
        assert_eq!(other.map(f64::to_bits), want.map(f64::to_bits));
        assert_ne!(fresh, want);
    }
}
