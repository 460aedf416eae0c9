//! The multilayer perceptrons every model of this system is built from, in two forms:
//!
//! - [`CandleMlp`]: candle variables and autograd, for training;
//! - [`Mlp`]: plain `f32` over preallocated buffers, batched, for the controller, which
//!   evaluates the model tens of thousands of times per control step.
//!
//! Both use PyTorch's names for `nn.Sequential(Linear, ELU, Linear, ELU, …, Linear)`:
//! `net.{2k}.weight` (`[out, in]`) and `net.{2k}.bias`. The batched form stores each weight
//! transposed and zero-padded to a multiple of [`LANES`] outputs, so that its inner loop runs over
//! whole SIMD registers held in place (const-generic accumulators, the sum over inputs split into
//! two or four independent partial sums so a narrow layer does not wait on multiply–add
//! latency). Where the CPU has AVX-512 or AVX2 + FMA the loop is compiled for them (selected at
//! run time, so the binary runs anywhere).

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor, Var};

#[cfg(target_arch = "x86_64")]
#[path = "mlp_simd.rs"]
mod simd;
use rand::RngExt;

/// Outputs are padded to a multiple of this.
pub const LANES: usize = 8;

/// Rounds `n` up to a multiple of [`LANES`].
pub fn padded(n: usize) -> usize {
    n.div_ceil(LANES) * LANES
}

/// Layer sizes: `input → hidden… → output`, ELU between layers, none after the last.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MlpShape {
    /// Inputs.
    pub input: usize,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Outputs.
    pub output: usize,
}

impl MlpShape {
    /// `(in, out)` of each linear layer.
    pub fn layers(&self) -> Vec<(usize, usize)> {
        let mut dims = vec![self.input];
        dims.extend(&self.hidden);
        dims.push(self.output);
        dims.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// Tensor names and shapes, PyTorch style.
    pub fn tensor_shapes(&self, prefix: &str) -> Vec<(String, Vec<usize>)> {
        self.layers()
            .iter()
            .enumerate()
            .flat_map(|(k, (i, o))| {
                [
                    (format!("{prefix}.{}.weight", 2 * k), vec![*o, *i]),
                    (format!("{prefix}.{}.bias", 2 * k), vec![*o]),
                ]
            })
            .collect()
    }

    /// Multiply–adds of one evaluation.
    pub fn macs(&self) -> usize {
        self.layers().iter().map(|(i, o)| i * o).sum()
    }
}

/// ELU with α = 1, branch-free so that loops over it vectorise.
#[inline(always)]
pub fn elu(x: f32) -> f32 {
    if x > 0.0 {
        x
    } else {
        crate::fastmath::exp(x.max(-30.0)) - 1.0
    }
}

/// One linear layer for batched inference.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// Inputs read from each row (a row may be wider: see `stride_in`).
    pub input: usize,
    /// Padded outputs written per row.
    pub output: usize,
    /// `[input][output]`, transposed and padded with zeros.
    pub wt: Vec<f32>,
    /// Padded bias.
    pub bias: Vec<f32>,
}

impl Dense {
    /// From PyTorch's `[out, in]` weight and `[out]` bias, padding outputs to `out_padded`.
    pub fn from_torch(w: &[f32], b: &[f32], input: usize, out: usize, out_padded: usize) -> Self {
        let mut wt = vec![0.0; input * out_padded];
        for o in 0..out {
            for i in 0..input {
                wt[i * out_padded + o] = w[o * input + i];
            }
        }
        let mut bias = vec![0.0; out_padded];
        bias[..out].copy_from_slice(&b[..out]);
        Self {
            input,
            output: out_padded,
            wt,
            bias,
        }
    }

    /// `out[r] = act(x[r] · W + bias_r)` for `rows` rows; `x` rows are `stride_in` apart; the
    /// bias of row r is `row_bias[r]` if given (a per-row bias of `output` values), else the
    /// layer's own.
    pub fn forward(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: bool,
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has the features the function is compiled for.
                unsafe { self.forward_avx512(rows, x, stride_in, row_bias, out, act) };
                return;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU has the features the function is compiled for.
                unsafe { self.forward_avx2(rows, x, stride_in, row_bias, out, act) };
                return;
            }
        }
        self.forward_portable(rows, x, stride_in, row_bias, out, act);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn forward_avx2(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: bool,
    ) {
        let (wt, input, bias) = (&self.wt, self.input, &self.bias);
        // SAFETY: this function is only called where the CPU has AVX2 and FMA.
        unsafe {
            match self.output {
                16 => {
                    simd::rows_avx2::<2, 6>(wt, input, bias, row_bias, x, stride_in, rows, out, act)
                }
                32 => {
                    simd::rows_avx2::<4, 3>(wt, input, bias, row_bias, x, stride_in, rows, out, act)
                }
                64 => {
                    simd::rows_avx2::<8, 1>(wt, input, bias, row_bias, x, stride_in, rows, out, act)
                }
                _ => self.forward_portable(rows, x, stride_in, row_bias, out, act),
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    fn forward_avx512(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: bool,
    ) {
        let (wt, input, bias) = (&self.wt, self.input, &self.bias);
        // SAFETY: this function is only called where the CPU has AVX-512F.
        unsafe {
            match self.output {
                16 => simd::rows_avx512::<1, 8>(
                    wt, input, bias, row_bias, x, stride_in, rows, out, act,
                ),
                32 => simd::rows_avx512::<2, 6>(
                    wt, input, bias, row_bias, x, stride_in, rows, out, act,
                ),
                64 => simd::rows_avx512::<4, 4>(
                    wt, input, bias, row_bias, x, stride_in, rows, out, act,
                ),
                _ => self.forward_portable(rows, x, stride_in, row_bias, out, act),
            }
        }
    }

    #[inline(always)]
    fn forward_portable(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: bool,
    ) {
        // Partial sums per width, measured on this machine's Xeon: enough independent
        // accumulators to hide the multiply–add latency, few enough to stay in registers.
        match self.output {
            // 16, 32 and 64 outputs: one chain per output, the AVX-512 kernel's order.
            8 => self.rows_fixed::<8, 4>(rows, x, stride_in, row_bias, out, act),
            16 => self.rows_fixed::<16, 1>(rows, x, stride_in, row_bias, out, act),
            24 => self.rows_fixed::<24, 2>(rows, x, stride_in, row_bias, out, act),
            32 => self.rows_fixed::<32, 1>(rows, x, stride_in, row_bias, out, act),
            48 => self.rows_fixed::<48, 2>(rows, x, stride_in, row_bias, out, act),
            64 => self.rows_fixed::<64, 1>(rows, x, stride_in, row_bias, out, act),
            72 => self.rows_fixed::<72, 2>(rows, x, stride_in, row_bias, out, act),
            128 => self.rows_fixed::<128, 2>(rows, x, stride_in, row_bias, out, act),
            _ => self.rows_any(rows, x, stride_in, row_bias, out, act),
        }
    }

    #[inline(always)]
    fn rows_fixed<const N: usize, const P: usize>(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: bool,
    ) {
        for r in 0..rows {
            self.row_split::<N, P>(r, x, stride_in, row_bias, out, act);
        }
    }

    /// One row with the sum over inputs split into `P` independent partial sums: a narrow
    /// layer has too few accumulators to hide the multiply–add latency otherwise.
    #[inline(always)]
    fn row_split<const N: usize, const P: usize>(
        &self,
        r: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: bool,
    ) {
        let (wt, _) = self.wt[..self.input * N].as_chunks::<N>();
        let xr = &x[r * stride_in..r * stride_in + self.input];
        let mut acc = [[0.0f32; N]; P];
        match row_bias {
            Some(b) => acc[0].copy_from_slice(&b[r * N..(r + 1) * N]),
            None => acc[0].copy_from_slice(&self.bias[..N]),
        }
        let (wc, wrest) = wt.as_chunks::<P>();
        let (xc, xrest) = xr.as_chunks::<P>();
        for (ws, xs) in wc.iter().zip(xc) {
            for p in 0..P {
                let a = xs[p];
                for j in 0..N {
                    acc[p][j] = a.mul_add(ws[p][j], acc[p][j]);
                }
            }
        }
        for (w, a) in wrest.iter().zip(xrest) {
            for j in 0..N {
                acc[0][j] = a.mul_add(w[j], acc[0][j]);
            }
        }
        let mut sum = acc[0];
        for p in 1..P {
            for j in 0..N {
                sum[j] += acc[p][j];
            }
        }
        if act {
            for v in &mut sum {
                *v = elu(*v);
            }
        }
        out[r * N..(r + 1) * N].copy_from_slice(&sum);
    }

    fn rows_any(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        row_bias: Option<&[f32]>,
        out: &mut [f32],
        act: bool,
    ) {
        let n = self.output;
        for r in 0..rows {
            let o = &mut out[r * n..(r + 1) * n];
            match row_bias {
                Some(b) => o.copy_from_slice(&b[r * n..(r + 1) * n]),
                None => o.copy_from_slice(&self.bias),
            }
            let xr = &x[r * stride_in..r * stride_in + self.input];
            for (a, w) in xr.iter().zip(self.wt.chunks_exact(n)) {
                for j in 0..n {
                    o[j] = a.mul_add(w[j], o[j]);
                }
            }
            if act {
                for v in o.iter_mut() {
                    *v = elu(*v);
                }
            }
        }
    }
}

/// Why a set of tensors does not make the network.
#[derive(Debug, thiserror::Error)]
pub enum ShapeError {
    /// A tensor is missing.
    #[error("tensor `{0}` is missing")]
    Missing(String),
    /// A tensor has the wrong number of values.
    #[error("tensor `{name}` has {found} values, expected {expected}")]
    Size {
        /// The tensor.
        name: String,
        /// How many it has.
        found: usize,
        /// How many the shape needs.
        expected: usize,
    },
}

/// A perceptron for batched inference (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// Its shape.
    pub shape: MlpShape,
    /// The layers, first to last.
    pub layers: Vec<Dense>,
}

impl Mlp {
    /// From named tensors (`prefix.{2k}.weight|bias`, row-major).
    pub fn from_tensors(
        tensors: &HashMap<String, Vec<f32>>,
        prefix: &str,
        shape: &MlpShape,
    ) -> Result<Self, ShapeError> {
        let get = |name: String, n: usize| -> Result<&Vec<f32>, ShapeError> {
            let t = tensors
                .get(&name)
                .ok_or_else(|| ShapeError::Missing(name.clone()))?;
            if t.len() != n {
                return Err(ShapeError::Size {
                    name,
                    found: t.len(),
                    expected: n,
                });
            }
            Ok(t)
        };
        let mut layers = Vec::new();
        for (k, (i, o)) in shape.layers().into_iter().enumerate() {
            let w = get(format!("{prefix}.{}.weight", 2 * k), i * o)?;
            let b = get(format!("{prefix}.{}.bias", 2 * k), o)?;
            layers.push(Dense::from_torch(w, b, i, o, padded(o)));
        }
        Ok(Self {
            shape: shape.clone(),
            layers,
        })
    }

    /// Widest padded layer output (the scratch each of two ping-pong buffers needs per row).
    pub fn widest(&self) -> usize {
        self.layers.iter().map(|l| l.output).max().unwrap_or(0)
    }

    /// Evaluates `rows` rows of `x` (`input` values each, `stride_in` apart) into `out`
    /// (`padded(output)` values per row), with `a`, `b` scratch of `rows × widest()` each.
    /// `first_bias`: a per-row bias for the first layer instead of its own.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        rows: usize,
        x: &[f32],
        stride_in: usize,
        first_bias: Option<&[f32]>,
        a: &mut [f32],
        b: &mut [f32],
        out: &mut [f32],
    ) {
        let last = self.layers.len() - 1;
        let mut width = stride_in;
        for (k, layer) in self.layers.iter().enumerate() {
            let bias = if k == 0 { first_bias } else { None };
            let n = layer.output;
            if k == last {
                let src: &[f32] = if k == 0 {
                    x
                } else if k % 2 == 1 {
                    a
                } else {
                    b
                };
                layer.forward(rows, src, width, bias, &mut out[..rows * n], false);
            } else if k == 0 {
                layer.forward(rows, x, width, bias, &mut a[..rows * n], true);
            } else if k % 2 == 1 {
                layer.forward(rows, a, width, bias, &mut b[..rows * n], true);
            } else {
                layer.forward(rows, b, width, bias, &mut a[..rows * n], true);
            }
            width = n;
        }
    }
}

/// The trainable perceptron in candle.
pub struct CandleMlp {
    /// `(weight, bias)` per layer, PyTorch layout.
    pub layers: Vec<(Var, Var)>,
    shape: MlpShape,
}

impl CandleMlp {
    /// Fresh weights, uniform in ±1/√fan_in as PyTorch's `nn.Linear` initialises them; the last
    /// layer scaled by `last_scale` (a small first flow for the ANODE).
    pub fn new(
        shape: &MlpShape,
        rng: &mut impl rand::Rng,
        last_scale: f64,
    ) -> candle_core::Result<Self> {
        let dims = shape.layers();
        let mut layers = Vec::new();
        for (k, (i, o)) in dims.iter().enumerate() {
            let bound =
                1.0 / (*i as f64).sqrt() * if k + 1 == dims.len() { last_scale } else { 1.0 };
            let mut draw = |n: usize| -> Vec<f32> {
                (0..n)
                    .map(|_| ((2.0 * rng.random::<f64>() - 1.0) * bound) as f32)
                    .collect()
            };
            let w = Tensor::from_vec(draw(i * o), (*o, *i), &Device::Cpu)?;
            let b = Tensor::from_vec(draw(*o), *o, &Device::Cpu)?;
            layers.push((Var::from_tensor(&w)?, Var::from_tensor(&b)?));
        }
        Ok(Self {
            layers,
            shape: shape.clone(),
        })
    }

    /// The trainable variables.
    pub fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|(w, b)| [w.clone(), b.clone()])
            .collect()
    }

    /// `x` `[batch, input]` → `[batch, output]`.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let last = self.layers.len() - 1;
        let mut h = x.clone();
        for (k, (w, b)) in self.layers.iter().enumerate() {
            h = h
                .matmul(&w.as_tensor().t()?)?
                .broadcast_add(b.as_tensor())?;
            if k < last {
                h = h.elu(1.0)?;
            }
        }
        Ok(h)
    }

    /// The weights as named arrays under `prefix`.
    pub fn tensors(&self, prefix: &str) -> candle_core::Result<HashMap<String, Vec<f32>>> {
        let mut out = HashMap::new();
        for (k, (w, b)) in self.layers.iter().enumerate() {
            out.insert(
                format!("{prefix}.{}.weight", 2 * k),
                w.as_tensor().flatten_all()?.to_vec1::<f32>()?,
            );
            out.insert(
                format!("{prefix}.{}.bias", 2 * k),
                b.as_tensor().to_dtype(DType::F32)?.to_vec1::<f32>()?,
            );
        }
        Ok(out)
    }

    /// Overwrites the weights with `tensors` (to restore the best iteration).
    pub fn set_tensors(
        &self,
        tensors: &HashMap<String, Vec<f32>>,
        prefix: &str,
    ) -> candle_core::Result<()> {
        for (k, (w, b)) in self.layers.iter().enumerate() {
            for (var, name) in [(w, "weight"), (b, "bias")] {
                if let Some(v) = tensors.get(&format!("{prefix}.{}.{name}", 2 * k)) {
                    var.set(&Tensor::from_vec(v.clone(), var.shape(), &Device::Cpu)?)?;
                }
            }
        }
        Ok(())
    }

    /// Its shape.
    pub fn shape(&self) -> &MlpShape {
        &self.shape
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn batched_inference_matches_candle() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let shape = MlpShape {
            input: 70,
            hidden: vec![64, 32, 16],
            output: 67,
        };
        let net = CandleMlp::new(&shape, &mut rng, 1.0).expect("net");
        let mlp =
            Mlp::from_tensors(&net.tensors("net").expect("tensors"), "net", &shape).expect("shape");
        // Whole blocks of rows and rows left over, for every layer width.
        for rows in [1, 5, 21] {
            let x: Vec<f32> = (0..rows * 70)
                .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
                .collect();
            let want = net
                .forward(&Tensor::from_vec(x.clone(), (rows, 70), &Device::Cpu).expect("x"))
                .and_then(|t| t.to_vec2::<f32>())
                .expect("forward");
            let w = mlp.widest();
            let (mut a, mut b, mut out) = (
                vec![0.0; rows * w],
                vec![0.0; rows * w],
                vec![0.0; rows * 72],
            );
            mlp.forward(rows, &x, 70, None, &mut a, &mut b, &mut out);
            for r in 0..rows {
                for j in 0..67 {
                    assert!(
                        (out[r * 72 + j] - want[r][j]).abs() < 1e-5,
                        "{rows} rows: row {r} out {j}"
                    );
                }
                assert!(out[r * 72 + 67..r * 72 + 72].iter().all(|v| *v == 0.0));
            }
        }
    }

    /// The kernel this CPU selects computes the portable code's bits, with and without a per-row
    /// bias, so a run repeats on every machine.
    #[test]
    fn every_kernel_computes_the_same_bits() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for out_width in [16, 32, 64, 72] {
            let shape = MlpShape {
                input: 67,
                hidden: vec![],
                output: out_width,
            };
            let net = CandleMlp::new(&shape, &mut rng, 1.0).expect("net");
            let mlp = Mlp::from_tensors(&net.tensors("net").expect("tensors"), "net", &shape)
                .expect("shape");
            let layer = &mlp.layers[0];
            let n = layer.output;
            for rows in [1, 4, 7, 13] {
                let x: Vec<f32> = (0..rows * 67)
                    .map(|i| ((i * 53 % 97) as f32 / 20.0) - 2.5)
                    .collect();
                let row_bias: Vec<f32> = (0..rows * n).map(|i| (i % 7) as f32 * 0.1).collect();
                for bias in [None, Some(row_bias.as_slice())] {
                    for act in [false, true] {
                        let (mut fast, mut slow) = (vec![0.0; rows * n], vec![0.0; rows * n]);
                        layer.forward(rows, &x, 67, bias, &mut fast, act);
                        layer.forward_portable(rows, &x, 67, bias, &mut slow, act);
                        let same = |a: &[f32], b: &[f32]| {
                            a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits())
                        };
                        assert!(
                            same(&fast, &slow),
                            "{out_width} outputs, {rows} rows, act {act}"
                        );
                        #[cfg(target_arch = "x86_64")]
                        if std::arch::is_x86_feature_detected!("avx2")
                            && std::arch::is_x86_feature_detected!("fma")
                        {
                            let mut avx2 = vec![0.0; rows * n];
                            // SAFETY: the CPU has the features.
                            unsafe { layer.forward_avx2(rows, &x, 67, bias, &mut avx2, act) };
                            assert!(same(&avx2, &slow), "AVX2: {out_width} outputs, {rows} rows");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn elu_is_accurate() {
        for i in -3000..300 {
            let x = i as f32 * 0.01;
            let want = if x > 0.0 { x } else { x.exp_m1() };
            assert!((elu(x) - want).abs() < 1e-6, "{x}");
        }
    }

    #[test]
    fn missing_or_misshapen_tensors_are_named() {
        let shape = MlpShape {
            input: 2,
            hidden: vec![3],
            output: 1,
        };
        let mut t = HashMap::new();
        assert!(matches!(
            Mlp::from_tensors(&t, "net", &shape),
            Err(ShapeError::Missing(n)) if n == "net.0.weight"
        ));
        t.insert("net.0.weight".to_owned(), vec![0.0; 5]);
        assert!(matches!(
            Mlp::from_tensors(&t, "net", &shape),
            Err(ShapeError::Size { expected: 6, .. })
        ));
    }
}
