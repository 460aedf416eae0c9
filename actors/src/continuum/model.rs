//! The learned forward models of the robot, their weights files, and their batched inference.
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
//! Inputs and tips are normalised (`ũ = (u − u_offset)·u_scale`, `x = x̃ / x_scale + x_offset`)
//! with constants stored beside the weights (`norm.*`). A weights file is safetensors with
//! PyTorch names (`net.{2k}.weight|bias`), metadata `model`, `architecture`, `version`; loading
//! checks every tensor's presence, shape and finiteness and names what is wrong.
//!
//! Batched ANODE inference works on chunks of [`CHUNK`] rows so that the solver's buffers (the
//! stage and history vectors of 32 rows) stay in the L1/L2 cache, and folds the constant input
//! into the first layer's bias once per solve (the field sees `ũ` at every evaluation).

use std::collections::HashMap;

use super::mlp::{Dense, Mlp, MlpShape, ShapeError, padded};
use super::solver::Method;

/// Rows one solve works on at a time.
pub const CHUNK: usize = 32;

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

    /// The network's shape.
    pub fn shape(&self) -> MlpShape {
        let (input, output) = match self.kind {
            ModelKind::Anode | ModelKind::Node => (self.state_dim() + 3, self.state_dim()),
            ModelKind::Mlp => (3, 3),
            ModelKind::Narx => (6, 3),
        };
        MlpShape {
            input,
            hidden: self.hidden.clone(),
            output,
        }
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
    pub fn check(&self) -> Result<(), String> {
        if self.hidden.is_empty()
            || self.hidden.len() > 6
            || self.hidden.iter().any(|h| !(1..=256).contains(h))
        {
            return Err("hidden: 1..=6 layers of 1..=256 units".into());
        }
        if self.kind == ModelKind::Anode && self.augment() > 128 {
            return Err("anode: augment ≤ 128".into());
        }
        if self.kind == ModelKind::Node && self.augment.is_some_and(|p| p > 0) {
            return Err(
                "node: no augmented dimensions (augment 0 or absent; kind: anode has them)".into(),
            );
        }
        if self.kind.is_flow() && !(1..=64).contains(&self.steps) {
            return Err(format!("{}: steps in 1..=64", self.kind.name()));
        }
        Ok(())
    }

    /// Every tensor the weights file holds, with its shape.
    pub fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = self.shape().tensor_shapes("net");
        for name in ["u_offset", "u_scale", "x_offset", "x_scale"] {
            v.push((format!("norm.{name}"), vec![3]));
        }
        v
    }
}

/// Normalisation of inputs and tips.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalisation {
    /// Subtracted from the input.
    pub u_offset: [f32; 3],
    /// Then multiplied.
    pub u_scale: [f32; 3],
    /// Added to the de-scaled tip.
    pub x_offset: [f32; 3],
    /// Tips are `x̃ / x_scale + x_offset`.
    pub x_scale: [f32; 3],
}

impl Normalisation {
    /// From samples of inputs and tips: centred on their means, scaled by their spreads (the
    /// largest deviation per axis, at least `floor`).
    pub fn fit(u: &[[f64; 3]], x: &[[f64; 3]]) -> Self {
        fn axis(v: &[[f64; 3]], floor: f64) -> ([f32; 3], [f32; 3]) {
            let n = v.len().max(1) as f64;
            let mut off = [0.0f32; 3];
            let mut scale = [1.0f32; 3];
            for i in 0..3 {
                let mean = v.iter().map(|s| s[i]).sum::<f64>() / n;
                let spread = v.iter().map(|s| (s[i] - mean).abs()).fold(floor, f64::max);
                off[i] = mean as f32;
                scale[i] = (1.0 / spread) as f32;
            }
            (off, scale)
        }
        let (u_offset, u_scale) = axis(u, 1e-4);
        let (x_offset, x_scale) = axis(x, 1e-3);
        Self {
            u_offset,
            u_scale,
            x_offset,
            x_scale,
        }
    }
}

/// Why weights were refused.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// Not a readable safetensors file.
    #[error("not a safetensors file: {0}")]
    Format(#[from] safetensors::SafeTensorError),
    /// Metadata missing or naming another model.
    #[error("weights are for {found}, expected {expected}")]
    Architecture {
        /// What the file says.
        found: String,
        /// What was asked for.
        expected: String,
    },
    /// A tensor missing, of the wrong type or shape.
    #[error("tensor `{name}`: {problem}")]
    Tensor {
        /// The tensor.
        name: String,
        /// What is wrong.
        problem: String,
    },
    /// NaN or infinity.
    #[error("tensor `{0}` holds non-finite values")]
    NonFinite(String),
    /// The tensors do not make the network.
    #[error(transparent)]
    Shape(#[from] ShapeError),
    /// The file could not be sealed for offering.
    #[error("sealing the weights: {0}")]
    Seal(String),
    /// A normalisation scale is zero.
    #[error("normalisation scale `{0}` is zero")]
    ZeroScale(String),
}

/// A model's weights as named `f32` arrays.
#[derive(Clone, Debug, PartialEq)]
pub struct Weights {
    /// What they are for.
    pub spec: ModelSpec,
    /// Name → values, row-major.
    pub tensors: HashMap<String, Vec<f32>>,
    /// Version (bumped per training run).
    pub version: u64,
}

impl Weights {
    /// Reads and checks a safetensors file for `spec`.
    pub fn from_safetensors(bytes: &[u8], spec: &ModelSpec) -> Result<Self, WeightsError> {
        let (_, meta) = safetensors::SafeTensors::read_metadata(bytes)?;
        let st = safetensors::SafeTensors::deserialize(bytes)?;
        let meta = meta.metadata().clone().unwrap_or_default();
        let (model, arch) = (meta.get("model"), meta.get("architecture"));
        if model.map(String::as_str) != Some(spec.kind.name()) || arch != Some(&spec.architecture())
        {
            return Err(WeightsError::Architecture {
                found: format!(
                    "`{}` ({})",
                    model.map_or("?", String::as_str),
                    arch.map_or("?", String::as_str)
                ),
                expected: format!("`{}` ({})", spec.kind.name(), spec.architecture()),
            });
        }
        let version = meta
            .get("version")
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        let mut tensors = HashMap::new();
        for (name, shape) in spec.tensor_shapes() {
            let problem = |p: String| WeightsError::Tensor {
                name: name.clone(),
                problem: p,
            };
            let t = st.tensor(&name).map_err(|_| problem("missing".into()))?;
            if t.dtype() != safetensors::Dtype::F32 {
                return Err(problem(format!("dtype {:?}, expected F32", t.dtype())));
            }
            if t.shape() != shape.as_slice() {
                return Err(problem(format!(
                    "shape {:?}, expected {shape:?}",
                    t.shape()
                )));
            }
            let values: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            if !values.iter().all(|v| v.is_finite()) {
                return Err(WeightsError::NonFinite(name));
            }
            tensors.insert(name, values);
        }
        for name in ["norm.u_scale", "norm.x_scale"] {
            if tensors[name].contains(&0.0) {
                return Err(WeightsError::ZeroScale(name.into()));
            }
        }
        Ok(Self {
            spec: spec.clone(),
            tensors,
            version,
        })
    }

    /// Writes the safetensors file (header keys sorted, so equal weights give equal bytes).
    pub fn to_safetensors(&self) -> Result<Vec<u8>, WeightsError> {
        let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for (name, shape) in self.spec.tensor_shapes() {
            let values = self
                .tensors
                .get(&name)
                .ok_or_else(|| WeightsError::Tensor {
                    name: name.clone(),
                    problem: "missing".into(),
                })?;
            owned.push((
                name,
                shape,
                values.iter().flat_map(|f| f.to_le_bytes()).collect(),
            ));
        }
        owned.sort_by(|a, b| a.0.cmp(&b.0));
        let mut views = Vec::new();
        for (name, shape, data) in &owned {
            views.push((
                name.clone(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data)?,
            ));
        }
        let meta: std::collections::BTreeMap<String, String> = [
            ("architecture".to_owned(), self.spec.architecture()),
            ("model".to_owned(), self.spec.kind.name().to_owned()),
            ("version".to_owned(), self.version.to_string()),
        ]
        .into();
        let bytes = safetensors::serialize(views, Some(meta.into_iter().collect()))?;
        // Sealing adds the digest the hot swap checks and rewrites the header with sorted keys
        // (the crate writes metadata in hash order), so equal weights give equal bytes.
        runtime_core::swap::seal(&bytes, None, None).map_err(|e| WeightsError::Seal(e.to_string()))
    }

    /// The normalisation stored with the weights (an error names a missing or short tensor,
    /// or a zero scale).
    pub fn normalisation(&self) -> Result<Normalisation, WeightsError> {
        let g = |n: &str| -> Result<[f32; 3], WeightsError> {
            let name = format!("norm.{n}");
            match self.tensors.get(&name) {
                Some(v) if v.len() == 3 => Ok([v[0], v[1], v[2]]),
                _ => Err(WeightsError::Tensor {
                    name,
                    problem: "missing or not 3 values".into(),
                }),
            }
        };
        let norm = Normalisation {
            u_offset: g("u_offset")?,
            u_scale: g("u_scale")?,
            x_offset: g("x_offset")?,
            x_scale: g("x_scale")?,
        };
        for (name, scale) in [
            ("norm.u_scale", norm.u_scale),
            ("norm.x_scale", norm.x_scale),
        ] {
            if scale.iter().any(|v| *v == 0.0 || !v.is_finite()) {
                return Err(WeightsError::ZeroScale(name.into()));
            }
        }
        Ok(norm)
    }

    /// Stores `norm` into the tensors.
    pub fn set_normalisation(&mut self, norm: &Normalisation) {
        for (n, v) in [
            ("u_offset", norm.u_offset),
            ("u_scale", norm.u_scale),
            ("x_offset", norm.x_offset),
            ("x_scale", norm.x_scale),
        ] {
            self.tensors.insert(format!("norm.{n}"), v.to_vec());
        }
    }
}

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
    /// The same model on the GPU, for batches of [`super::gpu::MIN_ROWS`] rows or more.
    #[cfg(feature = "cuda")]
    gpu: Option<super::gpu::CudaModel>,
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
    pub fn with_cuda(weights: &Weights) -> Result<Self, super::gpu::GpuError> {
        let mut model = Self::new(weights)?;
        model.gpu = Some(super::gpu::CudaModel::new(weights)?);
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
    /// With a GPU attached ([`Self::with_cuda`]) batches of [`super::gpu::MIN_ROWS`] rows or
    /// more run there. If the GPU fails, the error is logged, the GPU dropped, and this and
    /// every later batch computed on the CPU.
    pub fn predict(&mut self, x: &[f32], u: &[f32], out: &mut [f32]) {
        let rows = u.len() / 3;
        #[cfg(feature = "cuda")]
        if rows >= super::gpu::MIN_ROWS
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
        let nm = self.norm;
        let stride = self.spec.shape().input;
        for r in 0..n {
            let row = &mut self.rows_in[r * stride..(r + 1) * stride];
            let mut c = 0;
            if self.spec.kind == ModelKind::Narx {
                for i in 0..3 {
                    let xi = x.map_or(0.0, |x| x[3 * r + i]);
                    row[i] = (xi - nm.x_offset[i]) * nm.x_scale[i];
                }
                c = 3;
            }
            for i in 0..3 {
                row[c + i] = (u[3 * r + i] - nm.u_offset[i]) * nm.u_scale[i];
            }
        }
        let b = &mut self.buffers;
        self.net.forward(
            n,
            &self.rows_in,
            stride,
            None,
            &mut b.a,
            &mut b.b,
            &mut self.rows_out,
        );
        let w = padded(3);
        for r in 0..n {
            for i in 0..3 {
                out[3 * r + i] = self.rows_out[r * w + i] / nm.x_scale[i] + nm.x_offset[i];
            }
        }
    }

    fn anode_chunk(&mut self, n: usize, u: &[f32], out: &mut [f32]) {
        let nm = self.norm;
        let w = self.width;
        let h0 = self.net.layers[0].output;
        let b = &mut self.buffers;
        for r in 0..n {
            let bias = &mut b.first_bias[r * h0..(r + 1) * h0];
            bias.copy_from_slice(&self.net.layers[0].bias);
            for i in 0..3 {
                let ui = (u[3 * r + i] - nm.u_offset[i]) * nm.u_scale[i];
                for (o, wi) in bias.iter_mut().zip(&self.input_rows[i * h0..(i + 1) * h0]) {
                    *o += ui * wi;
                }
            }
        }
        let steps = self.spec.steps.max(1);
        let h = 1.0 / steps as f32;
        let net = &self.net;
        let field = |src: &[f32], dst: &mut [f32], fb: &[f32], a: &mut [f32], bb: &mut [f32]| {
            net.forward(n, src, w, Some(fb), a, bb, dst);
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
                out[3 * r + i] = z[r * w + i] / nm.x_scale[i] + nm.x_offset[i];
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

#[cfg(test)]
#[path = "model_tests.rs"]
pub(crate) mod tests;
