//! The stacked LSTM's forward pass over a batch of sequences and its backward pass through
//! time, for a loss on the head's output after the last step (see the module docs; the gates
//! and tensor names are [`crate::nn::lstm`]'s).

use std::collections::HashMap;
use std::ops::Range;

use super::{Params, add_column_sums, gemm, mse_grad};
use crate::nn::{LstmSpec, WeightsError};

use crate::nn::kernels::{sigmoid, tanh};

struct Layer {
    input: usize,
    w_ih: Range<usize>,
    w_hh: Range<usize>,
    b_ih: Range<usize>,
    b_hh: Range<usize>,
}

/// What the forward pass keeps of one layer at one step, `[batch, ·]`.
#[derive(Clone, Default)]
struct Step {
    /// The gates after their activations, `[i f g o]` per row (`4h`).
    gates: Vec<f32>,
    /// Cell state.
    c: Vec<f32>,
    /// `tanh(c)`.
    tanh_c: Vec<f32>,
    /// Hidden state (the next layer's input).
    h: Vec<f32>,
}

/// An LSTM with a linear head being trained on its last step's output, with buffers for
/// batches of up to `capacity` sequences of up to `steps` steps.
pub struct LstmTrainer {
    spec: LstmSpec,
    params: Params,
    layers: Vec<Layer>,
    head_w: Range<usize>,
    head_b: Range<usize>,
    /// The input of each step, `[batch, input]`.
    xs: Vec<Vec<f32>>,
    /// `[layer][step]`.
    cache: Vec<Vec<Step>>,
    out: Vec<f32>,
    grads: Vec<f32>,
    d_out: Vec<f32>,
    /// Gradient flowing into each step's hidden state from above (the head or the next layer).
    dh_in: Vec<Vec<f32>>,
    dx: Vec<Vec<f32>>,
    dz: Vec<f32>,
    dh: Vec<f32>,
    dc: Vec<f32>,
    capacity: usize,
    steps: usize,
}

impl LstmTrainer {
    /// The trainer of `spec`'s network starting from `tensors` (as [`crate::nn::LstmNet`]
    /// writes them), for batches of up to `capacity` sequences of up to `steps` steps.
    pub fn new(
        spec: &LstmSpec,
        tensors: &HashMap<String, Vec<f32>>,
        capacity: usize,
        steps: usize,
    ) -> Result<Self, WeightsError> {
        spec.check()?;
        let params = Params::from_tensors(&spec.network_shapes(), tensors)?;
        let range = |name: String| {
            params
                .range(&name)
                .ok_or(WeightsError::Spec("LSTM tensor missing"))
        };
        let mut layers = Vec::new();
        for k in 0..spec.layers {
            layers.push(Layer {
                input: if k == 0 { spec.input } else { spec.hidden },
                w_ih: range(format!("lstm.weight_ih_l{k}"))?,
                w_hh: range(format!("lstm.weight_hh_l{k}"))?,
                b_ih: range(format!("lstm.bias_ih_l{k}"))?,
                b_hh: range(format!("lstm.bias_hh_l{k}"))?,
            });
        }
        let (head_w, head_b) = (range("head.weight".into())?, range("head.bias".into())?);
        let (n, h, s) = (capacity.max(1), spec.hidden, steps.max(1));
        let step = Step {
            gates: vec![0.0; n * 4 * h],
            c: vec![0.0; n * h],
            tanh_c: vec![0.0; n * h],
            h: vec![0.0; n * h],
        };
        Ok(Self {
            xs: vec![vec![0.0; n * spec.input]; s],
            cache: vec![vec![step; s]; spec.layers],
            out: vec![0.0; n * spec.output],
            grads: vec![0.0; params.len()],
            d_out: vec![0.0; n * spec.output],
            dh_in: vec![vec![0.0; n * h]; s],
            dx: vec![vec![0.0; n * h.max(spec.input)]; s],
            dz: vec![0.0; n * 4 * h],
            dh: vec![0.0; n * h],
            dc: vec![0.0; n * h],
            spec: *spec,
            params,
            layers,
            head_w,
            head_b,
            capacity: n,
            steps: s,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The gradient of the last [`loss_and_grad`](Self::loss_and_grad).
    pub fn grads(&self) -> &[f32] {
        &self.grads
    }

    /// Parameters and gradient together (for the optimiser's step).
    pub fn params_and_grads(&mut self) -> (&mut [f32], &[f32]) {
        (&mut self.params.values, &self.grads)
    }

    /// Largest batch.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The head's output after the last step of `xs` (`[n, steps, input]`, from zero state):
    /// `[n, output]`.
    pub fn forward(&mut self, xs: &[f32], n: usize, steps: usize) -> &[f32] {
        let (i0, h, o) = (self.spec.input, self.spec.hidden, self.spec.output);
        assert!(n <= self.capacity && (1..=self.steps).contains(&steps));
        assert_eq!(xs.len(), n * steps * i0);
        for t in 0..steps {
            for b in 0..n {
                let src = &xs[(b * steps + t) * i0..(b * steps + t + 1) * i0];
                self.xs[t][b * i0..(b + 1) * i0].copy_from_slice(src);
            }
        }
        for k in 0..self.layers.len() {
            let (below, rest) = self.cache.split_at_mut(k);
            let layer_cache = &mut rest[0];
            let l = &self.layers[k];
            let p = &self.params.values;
            let bias: Vec<f32> = p[l.b_ih.clone()]
                .iter()
                .zip(&p[l.b_hh.clone()])
                .map(|(a, b)| a + b)
                .collect();
            for t in 0..steps {
                let (done, now) = layer_cache.split_at_mut(t);
                let cur = &mut now[0];
                let input: &[f32] = if k == 0 {
                    &self.xs[t][..n * l.input]
                } else {
                    &below[k - 1][t].h[..n * l.input]
                };
                let z = &mut cur.gates[..n * 4 * h];
                for row in z.chunks_exact_mut(4 * h) {
                    row.copy_from_slice(&bias);
                }
                gemm(
                    (n, l.input, 4 * h),
                    input,
                    false,
                    &p[l.w_ih.clone()],
                    true,
                    1.0,
                    z,
                );
                if t > 0 {
                    let prev = &done[t - 1].h[..n * h];
                    gemm((n, h, 4 * h), prev, false, &p[l.w_hh.clone()], true, 1.0, z);
                }
                for b in 0..n {
                    let g = &mut cur.gates[b * 4 * h..(b + 1) * 4 * h];
                    for j in 0..h {
                        let (gi, gf, gg, go) = (
                            sigmoid(g[j]),
                            sigmoid(g[h + j]),
                            tanh(g[2 * h + j]),
                            sigmoid(g[3 * h + j]),
                        );
                        g[j] = gi;
                        g[h + j] = gf;
                        g[2 * h + j] = gg;
                        g[3 * h + j] = go;
                        let c_prev = if t > 0 { done[t - 1].c[b * h + j] } else { 0.0 };
                        let c = gf * c_prev + gi * gg;
                        let tc = tanh(c);
                        cur.c[b * h + j] = c;
                        cur.tanh_c[b * h + j] = tc;
                        cur.h[b * h + j] = go * tc;
                    }
                }
            }
        }
        let top = &self.cache[self.layers.len() - 1][steps - 1].h[..n * h];
        let out = &mut self.out[..n * o];
        for row in out.chunks_exact_mut(o) {
            row.copy_from_slice(&self.params.values[self.head_b.clone()]);
        }
        gemm(
            (n, h, o),
            top,
            false,
            &self.params.values[self.head_w.clone()],
            true,
            1.0,
            out,
        );
        &self.out[..n * o]
    }

    /// The mean squared error of the last step's output against `target` (`[n, output]`),
    /// and its gradient into [`grads`](Self::grads).
    pub fn loss_and_grad(&mut self, xs: &[f32], target: &[f32], n: usize, steps: usize) -> f32 {
        self.forward(xs, n, steps);
        let o = self.spec.output;
        let loss = mse_grad(&self.out[..n * o], target, &mut self.d_out[..n * o]);
        self.backward(n, steps);
        loss
    }

    fn backward(&mut self, n: usize, steps: usize) {
        let (h, o) = (self.spec.hidden, self.spec.output);
        self.grads.iter_mut().for_each(|g| *g = 0.0);
        let top = self.layers.len() - 1;
        // The head.
        let d_out = &self.d_out[..n * o];
        let h_last = &self.cache[top][steps - 1].h[..n * h];
        gemm(
            (o, n, h),
            d_out,
            true,
            h_last,
            false,
            0.0,
            &mut self.grads[self.head_w.clone()],
        );
        add_column_sums(d_out, o, &mut self.grads[self.head_b.clone()]);
        for d in &mut self.dh_in[..steps] {
            d[..n * h].iter_mut().for_each(|v| *v = 0.0);
        }
        let w_head = &self.params.values[self.head_w.clone()];
        gemm(
            (n, o, h),
            d_out,
            false,
            w_head,
            false,
            0.0,
            &mut self.dh_in[steps - 1][..n * h],
        );
        for k in (0..self.layers.len()).rev() {
            let l = &self.layers[k];
            let dh = &mut self.dh[..n * h];
            let dc = &mut self.dc[..n * h];
            dh.iter_mut().for_each(|v| *v = 0.0);
            dc.iter_mut().for_each(|v| *v = 0.0);
            for t in (0..steps).rev() {
                let cur = &self.cache[k][t];
                let dz = &mut self.dz[..n * 4 * h];
                for (d, a) in dh.iter_mut().zip(&self.dh_in[t][..n * h]) {
                    *d += a;
                }
                for b in 0..n {
                    let g = &cur.gates[b * 4 * h..(b + 1) * 4 * h];
                    let z = &mut dz[b * 4 * h..(b + 1) * 4 * h];
                    for j in 0..h {
                        let q = b * h + j;
                        let (gi, gf, gg, go) = (g[j], g[h + j], g[2 * h + j], g[3 * h + j]);
                        let tc = cur.tanh_c[q];
                        let c_prev = if t > 0 {
                            self.cache[k][t - 1].c[q]
                        } else {
                            0.0
                        };
                        let dcq = dc[q] + dh[q] * go * (1.0 - tc * tc);
                        z[j] = dcq * gg * gi * (1.0 - gi);
                        z[h + j] = dcq * c_prev * gf * (1.0 - gf);
                        z[2 * h + j] = dcq * gi * (1.0 - gg * gg);
                        z[3 * h + j] = dh[q] * tc * go * (1.0 - go);
                        dc[q] = dcq * gf;
                    }
                }
                let input: &[f32] = if k == 0 {
                    &self.xs[t][..n * l.input]
                } else {
                    &self.cache[k - 1][t].h[..n * l.input]
                };
                let grads = &mut self.grads;
                gemm(
                    (4 * h, n, l.input),
                    dz,
                    true,
                    input,
                    false,
                    1.0,
                    &mut grads[l.w_ih.clone()],
                );
                if t > 0 {
                    let prev = &self.cache[k][t - 1].h[..n * h];
                    gemm(
                        (4 * h, n, h),
                        dz,
                        true,
                        prev,
                        false,
                        1.0,
                        &mut grads[l.w_hh.clone()],
                    );
                }
                add_column_sums(dz, 4 * h, &mut grads[l.b_ih.clone()]);
                add_column_sums(dz, 4 * h, &mut grads[l.b_hh.clone()]);
                let p = &self.params.values;
                // The hidden state's gradient one step back, and the input's (for the layer
                // below).
                gemm((n, 4 * h, h), dz, false, &p[l.w_hh.clone()], false, 0.0, dh);
                if k > 0 {
                    let dx = &mut self.dx[t][..n * l.input];
                    gemm(
                        (n, 4 * h, l.input),
                        dz,
                        false,
                        &p[l.w_ih.clone()],
                        false,
                        0.0,
                        dx,
                    );
                }
            }
            if k > 0 {
                for t in 0..steps {
                    let (dx, din) = (&self.dx[t], &mut self.dh_in[t]);
                    din[..n * h].copy_from_slice(&dx[..n * h]);
                }
            }
        }
    }
}
