//! [`ForwardModel`]: a model's batched inference, rows at a time, with its buffers (no
//! allocation per call).
//!
//! Batched ANODE inference works on chunks of [`CHUNK`] rows so that the solver's buffers (the
//! stage and history vectors of 32 rows) stay in the L1/L2 cache, and folds the constant input
//! into the first layer's bias once per solve (the field sees `ũ` at every evaluation). The
//! network is the shared [`Mlp`] over [`Dense`] layers.

use crate::nn::dense::{Dense, Rows, padded};
use crate::nn::{Mlp, Normalisation, WeightsError};

use super::super::solver::Method;
use super::{ModelKind, ModelSpec, Weights};

/// Rows one solve works on at a time.
pub const CHUNK: usize = 32;

/// Buffers of one chunk of ANODE solves.
struct SolveBuffers {
    z: Vec<f32>,
    stage: Vec<f32>,
    k: [Vec<f32>; 4],
    history: [Vec<f32>; 4],
    first_bias: Vec<f32>,
    a: Vec<f32>,
    b: Vec<f32>,
}

/// A model ready for batched inference, with its buffers (no allocation per call).
pub struct ForwardModel {
    spec: ModelSpec,
    norm: Normalisation,
    /// The network; for the ANODE its first layer reads only the state part of the input.
    net: Mlp,
    /// ANODE: the first layer's weights for the input part, `[3][hidden₀ padded]`.
    input_rows: Vec<f32>,
    width: usize,
    buffers: SolveBuffers,
    rows_in: Vec<f32>,
    rows_out: Vec<f32>,
    /// The same model on the GPU, for batches of [`super::super::gpu::MIN_ROWS`] rows or more.
    #[cfg(feature = "cuda")]
    gpu: Option<super::super::gpu::CudaModel>,
    /// Version of the weights.
    pub version: u64,
}

impl ForwardModel {
    /// Prepares `weights` for inference.
    pub fn new(weights: &Weights) -> Result<Self, WeightsError> {
        let spec = weights.spec.clone();
        let shape = spec.shape();
        let mut net = Mlp::from_tensors(&weights.tensors, "net", &shape)?;
        let width = padded(spec.state_dim());
        let mut input_rows = Vec::new();
        if spec.kind.is_flow() {
            let first = &net.layers[0];
            let n = first.output;
            let state = spec.state_dim();
            input_rows = first.wt[state * n..(state + 3) * n].to_vec();
            net.layers[0] = Dense {
                input: state,
                output: n,
                wt: first.wt[..state * n].to_vec(),
                bias: first.bias.clone(),
            };
        }
        let widest = net.widest().max(width);
        let buf = |n: usize| vec![0.0f32; CHUNK * n];
        let buffers = SolveBuffers {
            z: buf(width),
            stage: buf(width),
            k: [buf(width), buf(width), buf(width), buf(width)],
            history: [buf(width), buf(width), buf(width), buf(width)],
            first_bias: buf(net.layers[0].output),
            a: buf(widest),
            b: buf(widest),
        };
        Ok(Self {
            norm: weights.normalisation()?,
            spec,
            net,
            input_rows,
            width,
            buffers,
            rows_in: vec![0.0; CHUNK * 8],
            rows_out: vec![0.0; CHUNK * 8],
            #[cfg(feature = "cuda")]
            gpu: None,
            version: weights.version,
        })
    }

    /// Prepares `weights` for inference on the CPU and, for large batches, on GPU 0.
    #[cfg(feature = "cuda")]
    pub fn with_cuda(weights: &Weights) -> Result<Self, super::super::gpu::GpuError> {
        let mut model = Self::new(weights)?;
        model.gpu = Some(super::super::gpu::CudaModel::new(weights)?);
        Ok(model)
    }

    /// Whether large batches run on the GPU.
    pub fn on_gpu(&self) -> bool {
        #[cfg(feature = "cuda")]
        return self.gpu.is_some();
        #[cfg(not(feature = "cuda"))]
        false
    }

    /// What the model is.
    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// Network evaluations per predicted row.
    pub fn evaluations_per_row(&self) -> usize {
        match self.spec.kind {
            ModelKind::Anode | ModelKind::Node => self.spec.method.evaluations(self.spec.steps),
            _ => 1,
        }
    }

    /// The predicted tip after input `u` (rows × 3, m) from tip `x` (rows × 3, m; only the NARX
    /// reads it), into `out` (rows × 3, m).
    ///
    /// With a GPU attached ([`Self::with_cuda`]) batches of [`super::super::gpu::MIN_ROWS`] rows or
    /// more run there. If the GPU fails, the error is logged, the GPU dropped, and this and
    /// every later batch computed on the CPU.
    pub fn predict(&mut self, x: &[f32], u: &[f32], out: &mut [f32]) {
        let rows = u.len() / 3;
        #[cfg(feature = "cuda")]
        if rows >= super::super::gpu::MIN_ROWS
            && let Some(gpu) = &mut self.gpu
        {
            match gpu.predict(x, u, out) {
                Ok(()) => return,
                Err(e) => {
                    tracing::error!("continuum model on the GPU failed, going on on the CPU: {e}");
                    self.gpu = None;
                }
            }
        }
        let mut start = 0;
        while start < rows {
            let n = (rows - start).min(CHUNK);
            let (u_c, x_c) = (
                &u[3 * start..3 * (start + n)],
                x.get(3 * start..3 * (start + n)),
            );
            let o = &mut out[3 * start..3 * (start + n)];
            match self.spec.kind {
                ModelKind::Anode | ModelKind::Node => self.anode_chunk(n, u_c, o),
                ModelKind::Mlp | ModelKind::Narx => self.mlp_chunk(n, x_c, u_c, o),
            }
            start += n;
        }
    }

    fn mlp_chunk(&mut self, n: usize, x: Option<&[f32]>, u: &[f32], out: &mut [f32]) {
        let nm = &self.norm;
        let stride = self.net.spec.input();
        for r in 0..n {
            let row = &mut self.rows_in[r * stride..(r + 1) * stride];
            let mut c = 0;
            if self.spec.kind == ModelKind::Narx {
                for i in 0..3 {
                    let xi = x.map_or(0.0, |x| x[3 * r + i]);
                    row[i] = nm.output.to_network(i, xi);
                }
                c = 3;
            }
            for i in 0..3 {
                row[c + i] = nm.input.to_network(i, u[3 * r + i]);
            }
        }
        let b = &mut self.buffers;
        let rows = Rows::new(n, &self.rows_in, stride);
        self.net
            .forward(rows, &mut b.a, &mut b.b, &mut self.rows_out);
        let w = padded(3);
        for r in 0..n {
            for i in 0..3 {
                out[3 * r + i] = nm.output.from_network(i, self.rows_out[r * w + i]);
            }
        }
    }

    fn anode_chunk(&mut self, n: usize, u: &[f32], out: &mut [f32]) {
        let nm = &self.norm;
        let w = self.width;
        let h0 = self.net.layers[0].output;
        let b = &mut self.buffers;
        for r in 0..n {
            let bias = &mut b.first_bias[r * h0..(r + 1) * h0];
            bias.copy_from_slice(&self.net.layers[0].bias);
            for i in 0..3 {
                let ui = nm.input.to_network(i, u[3 * r + i]);
                for (o, wi) in bias.iter_mut().zip(&self.input_rows[i * h0..(i + 1) * h0]) {
                    *o += ui * wi;
                }
            }
        }
        let steps = self.spec.steps.max(1);
        let h = 1.0 / steps as f32;
        let net = &self.net;
        let field = |src: &[f32], dst: &mut [f32], fb: &[f32], a: &mut [f32], bb: &mut [f32]| {
            net.forward(Rows::new(n, src, w).with_bias(Some(fb)), a, bb, dst);
        };
        // stage = z + Σ c·v, over the used rows. A plain multiply and add, not `mul_add`: this
        // code is not compiled for FMA, where `mul_add` would be a library call per element.
        fn combine(z: &[f32], terms: &[(f32, &[f32])], out: &mut [f32]) {
            out.copy_from_slice(z);
            for (c, v) in terms {
                for (o, x) in out.iter_mut().zip(v.iter()) {
                    *o += c * x;
                }
            }
        }
        let SolveBuffers {
            z,
            stage,
            k,
            history,
            first_bias,
            a,
            b: bb,
        } = b;
        let len = n * w;
        let (z, stage) = (&mut z[..len], &mut stage[..len]);
        z.fill(0.0);
        let fb = &first_bias[..n * h0];
        let rk4 = |z: &mut [f32],
                   stage: &mut [f32],
                   k: &mut [Vec<f32>; 4],
                   a: &mut [f32],
                   bb: &mut [f32],
                   k1_known: bool| {
            let [k1, k2, k3, k4] = k;
            let (k1, k2, k3, k4) = (
                &mut k1[..len],
                &mut k2[..len],
                &mut k3[..len],
                &mut k4[..len],
            );
            if !k1_known {
                field(z, k1, fb, a, bb);
            }
            combine(z, &[(0.5 * h, &*k1)], stage);
            field(stage, k2, fb, a, bb);
            combine(z, &[(0.5 * h, &*k2)], stage);
            field(stage, k3, fb, a, bb);
            combine(z, &[(h, &*k3)], stage);
            field(stage, k4, fb, a, bb);
            combine(
                z,
                &[
                    (h / 6.0, &*k1),
                    (h / 3.0, &*k2),
                    (h / 3.0, &*k3),
                    (h / 6.0, &*k4),
                ],
                stage,
            );
            z.copy_from_slice(stage);
        };
        match self.spec.method {
            Method::Rk4 => {
                for _ in 0..steps {
                    rk4(z, stage, k, a, bb, false);
                }
            }
            Method::Abm4 => {
                // history[j] holds f at the point j steps back (rotated by index, not copied).
                let mut newest = 0usize;
                let mut known = 1usize;
                field(z, &mut history[0][..len], fb, a, bb);
                for step in 0..steps {
                    if known < 4 {
                        k[0][..len].copy_from_slice(&history[newest][..len]);
                        rk4(z, stage, k, a, bb, true);
                    } else {
                        let f = |j: usize| (newest + 4 - j) % 4;
                        let (f0, f1, f2, f3) = (f(0), f(1), f(2), f(3));
                        combine(
                            z,
                            &[
                                (55.0 * h / 24.0, &history[f0][..len]),
                                (-59.0 * h / 24.0, &history[f1][..len]),
                                (37.0 * h / 24.0, &history[f2][..len]),
                                (-9.0 * h / 24.0, &history[f3][..len]),
                            ],
                            stage,
                        );
                        let fp = &mut k[0][..len];
                        field(stage, fp, fb, a, bb);
                        combine(
                            z,
                            &[
                                (9.0 * h / 24.0, &*fp),
                                (19.0 * h / 24.0, &history[f0][..len]),
                                (-5.0 * h / 24.0, &history[f1][..len]),
                                (h / 24.0, &history[f2][..len]),
                            ],
                            stage,
                        );
                        z.copy_from_slice(stage);
                    }
                    if step + 1 < steps {
                        newest = (newest + 1) % 4;
                        field(z, &mut history[newest][..len], fb, a, bb);
                        known = (known + 1).min(4);
                    }
                }
            }
        }
        for r in 0..n {
            for i in 0..3 {
                out[3 * r + i] = nm.output.from_network(i, z[r * w + i]);
            }
        }
    }

    /// The tip predicted for one input from one tip (f64 convenience).
    pub fn predict_one(&mut self, x: &[f64; 3], u: &[f64; 3]) -> [f64; 3] {
        let xs = x.map(|v| v as f32);
        let us = u.map(|v| v as f32);
        let mut out = [0.0f32; 3];
        self.predict(&xs, &us, &mut out);
        out.map(f64::from)
    }

    /// `∂x⁺/∂u` at `(x, u)` by central differences of `step` (m), all seven points in one batch.
    pub fn jacobian(&mut self, x: &[f64; 3], u: &[f64; 3], step: f64) -> [[f64; 3]; 3] {
        let mut us = [0.0f32; 18];
        let mut xs = [0.0f32; 18];
        for j in 0..3 {
            for sign in 0..2 {
                let row = 2 * j + sign;
                for i in 0..3 {
                    us[3 * row + i] = u[i] as f32;
                    xs[3 * row + i] = x[i] as f32;
                }
                // Perturb in f64 and round once, so the difference is exactly `2·step` in f32
                // terms as closely as f32 allows.
                let d = if sign == 0 { step } else { -step };
                us[3 * row + j] = (u[j] + d) as f32;
            }
        }
        let mut out = [0.0f32; 18];
        self.predict(&xs, &us, &mut out);
        let mut jac = [[0.0; 3]; 3];
        for j in 0..3 {
            let du = f64::from(us[3 * (2 * j) + j]) - f64::from(us[3 * (2 * j + 1) + j]);
            for i in 0..3 {
                jac[i][j] =
                    (f64::from(out[3 * (2 * j) + i]) - f64::from(out[3 * (2 * j + 1) + i])) / du;
            }
        }
        jac
    }
}
