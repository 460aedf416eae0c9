//! One weights-file type for every network: [`Weights`], checked against what the network is
//! ([`Architecture`]), with its normalisation ([`Affine`], [`Normalisation`]) and one error
//! ([`WeightsError`]).
//!
//! The file is safetensors with PyTorch's tensor names (row-major `f32`), so a file written by
//! `safetensors.torch.save_file(module.state_dict())` loads as is ([`Weights::from_pytorch`]).
//! Files this runtime writes also carry metadata: `model` (which model of the system),
//! `architecture` (its sizes, so weights for another network are refused before a tensor is
//! read), `version` (the hot swap's ordering), and the digest the hot swap checks, added by
//! sealing ([`runtime_core::swap::seal`]), which also sorts the header so that equal weights
//! give equal bytes and a deterministic run the same trace digest.
//!
//! Normalisation constants travel as tensors beside the weights, `norm.{name}_offset` and
//! `norm.{name}_scale`. Whether a scale is a gain or a spread is the network's convention, not
//! the file's ([`ScaleForm`]); either way a zero scale is refused at load.

use std::collections::HashMap;

use super::tensors::{TensorError, TensorFile};

/// What a weights file is for: the model's name, its architecture, and every tensor it holds.
pub trait Architecture: Clone {
    /// The metadata `model`: which model of the system (a policy's name, a model kind).
    fn model(&self) -> String;
    /// The metadata `architecture`: the network's kind and sizes.
    fn architecture(&self) -> String;
    /// Every tensor name and shape the file holds, normalisation included.
    fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)>;
}

/// Why weights could not be read, checked or written.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The sizes asked for make no network (a zero size, no layer).
    #[error("invalid network spec: {0}")]
    Spec(&'static str),
    /// The file is not safetensors, or a tensor is missing, of another dtype or shape, or not
    /// finite.
    #[error(transparent)]
    Tensor(#[from] TensorError),
    /// The metadata names another model or architecture, or none.
    #[error("weights are for {found}, expected {expected}")]
    Architecture {
        /// What the file says.
        found: String,
        /// What the network is.
        expected: String,
    },
    /// A normalisation scale holds zero (or is not finite).
    #[error("normalisation scale `{0}` holds zero or a non-finite value")]
    ZeroScale(String),
    /// The file could not be sealed for offering.
    #[error("sealing the weights: {0}")]
    Seal(#[source] runtime_core::swap::Refusal),
}

impl WeightsError {
    /// `Ok` where `ok`, else [`WeightsError::Spec`] saying `why` (a spec's checks).
    pub fn require(ok: bool, why: &'static str) -> Result<(), Self> {
        if ok { Ok(()) } else { Err(Self::Spec(why)) }
    }
}

/// A network's weights as named `f32` arrays (row-major), checked against `spec`.
#[derive(Clone, Debug, PartialEq)]
pub struct Weights<S> {
    /// What they are for.
    pub spec: S,
    /// Name → values.
    pub tensors: HashMap<String, Vec<f32>>,
    /// The version in the metadata (0 where there is none).
    pub version: u64,
}

impl<S: Architecture> Weights<S> {
    /// Reads a file this runtime wrote for `spec`: the metadata must name `spec`'s model and
    /// architecture, and every tensor of [`Architecture::tensor_shapes`] must be there, `F32`,
    /// of its shape and finite (other tensors are ignored).
    pub fn from_safetensors(bytes: &[u8], spec: &S) -> Result<Self, WeightsError> {
        let file = TensorFile::open(bytes)?;
        let meta = file.metadata();
        let (model, arch) = (meta.get("model"), meta.get("architecture"));
        if model != Some(&spec.model()) || arch != Some(&spec.architecture()) {
            return Err(WeightsError::Architecture {
                found: format!(
                    "model `{}` ({})",
                    model.map_or("?", String::as_str),
                    arch.map_or("?", String::as_str)
                ),
                expected: format!("model `{}` ({})", spec.model(), spec.architecture()),
            });
        }
        let version = meta
            .get("version")
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        Self::read(&file, spec, version)
    }

    /// Reads a file without metadata, as PyTorch's `save_file` writes it: the tensors alone
    /// are checked, the version is 0.
    pub fn from_pytorch(bytes: &[u8], spec: &S) -> Result<Self, WeightsError> {
        Self::read(&TensorFile::open(bytes)?, spec, 0)
    }

    fn read(file: &TensorFile<'_>, spec: &S, version: u64) -> Result<Self, WeightsError> {
        let mut tensors = HashMap::new();
        for (name, shape) in spec.tensor_shapes() {
            let values = file.read(&name, &shape)?;
            tensors.insert(name, values);
        }
        let weights = Self {
            spec: spec.clone(),
            tensors,
            version,
        };
        weights.check_scales()?;
        Ok(weights)
    }

    /// Refuses a zero or non-finite value in any normalisation scale (`norm.*_scale`).
    fn check_scales(&self) -> Result<(), WeightsError> {
        for (name, values) in &self.tensors {
            if name.starts_with("norm.")
                && name.ends_with("_scale")
                && values.iter().any(|v| *v == 0.0 || !v.is_finite())
            {
                return Err(WeightsError::ZeroScale(name.clone()));
            }
        }
        Ok(())
    }

    /// The sealed safetensors file of these weights: every tensor of the spec, the metadata,
    /// and the digest; equal weights give equal bytes.
    pub fn to_safetensors(&self) -> Result<Vec<u8>, WeightsError> {
        let mut owned: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
        for (name, shape) in self.spec.tensor_shapes() {
            let values = self
                .tensors
                .get(&name)
                .ok_or_else(|| TensorError::Missing { name: name.clone() })?;
            let expected: usize = shape.iter().product();
            if values.len() != expected {
                return Err(TensorError::Shape {
                    name,
                    found: vec![values.len()],
                    expected: vec![expected],
                }
                .into());
            }
            owned.push((
                name,
                shape,
                values.iter().flat_map(|f| f.to_le_bytes()).collect(),
            ));
        }
        let mut views = Vec::with_capacity(owned.len());
        for (name, shape, data) in &owned {
            let view =
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data)
                    .map_err(TensorError::NotSafetensors)?;
            views.push((name.clone(), view));
        }
        let meta = HashMap::from([
            ("model".to_owned(), self.spec.model()),
            ("architecture".to_owned(), self.spec.architecture()),
            ("version".to_owned(), self.version.to_string()),
        ]);
        let bytes =
            safetensors::serialize(views, Some(meta)).map_err(TensorError::NotSafetensors)?;
        // Sealing adds the digest and rewrites the header with sorted keys (the crate writes
        // metadata in hash order).
        runtime_core::swap::seal(&bytes, None, None).map_err(WeightsError::Seal)
    }
}

impl<S> Weights<S> {
    /// The tensor `name`, which must hold `len` values.
    pub fn tensor(&self, name: &str, len: usize) -> Result<&[f32], WeightsError> {
        tensor(&self.tensors, name, len)
    }

    /// The normalisation `norm.{name}_offset` / `norm.{name}_scale` of `len` axes, read in
    /// `form`.
    pub fn affine(&self, name: &str, form: ScaleForm, len: usize) -> Result<Affine, WeightsError> {
        let offset = self.tensor(&format!("norm.{name}_offset"), len)?.to_vec();
        let scale_name = format!("norm.{name}_scale");
        let scale = self.tensor(&scale_name, len)?.to_vec();
        if scale.iter().any(|v| *v == 0.0 || !v.is_finite()) {
            return Err(WeightsError::ZeroScale(scale_name));
        }
        Ok(Affine {
            offset,
            scale,
            form,
        })
    }

    /// Stores `affine` as `norm.{name}_offset` / `norm.{name}_scale`.
    pub fn set_affine(&mut self, name: &str, affine: &Affine) {
        self.tensors
            .insert(format!("norm.{name}_offset"), affine.offset.clone());
        self.tensors
            .insert(format!("norm.{name}_scale"), affine.scale.clone());
    }
}

/// The tensor `name` of `tensors`, which must hold `len` values.
pub fn tensor<'a>(
    tensors: &'a HashMap<String, Vec<f32>>,
    name: &str,
    len: usize,
) -> Result<&'a [f32], WeightsError> {
    let values = tensors
        .get(name)
        .ok_or_else(|| TensorError::Missing { name: name.into() })?;
    if values.len() != len {
        return Err(TensorError::Shape {
            name: name.into(),
            found: vec![values.len()],
            expected: vec![len],
        }
        .into());
    }
    Ok(values)
}

/// What a stored scale means.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScaleForm {
    /// A gain: network units are `(raw − offset) · scale`, raw values `y / scale + offset`.
    Gain,
    /// A spread (a standard deviation): network units are `(raw − offset) / scale`, raw values
    /// `y · scale + offset`.
    Spread,
}

/// A per-axis affine normalisation between raw values and a network's units.
#[derive(Clone, Debug, PartialEq)]
pub struct Affine {
    /// Per axis, the raw value that maps to 0.
    pub offset: Vec<f32>,
    /// Per axis, the gain or spread ([`ScaleForm`]).
    pub scale: Vec<f32>,
    /// How `scale` is applied.
    pub form: ScaleForm,
}

impl Affine {
    /// The map that changes nothing, over `len` axes.
    pub fn identity(len: usize, form: ScaleForm) -> Self {
        Self {
            offset: vec![0.0; len],
            scale: vec![1.0; len],
            form,
        }
    }

    /// Axes.
    pub fn len(&self) -> usize {
        self.offset.len()
    }

    /// Whether it has no axis.
    pub fn is_empty(&self) -> bool {
        self.offset.is_empty()
    }

    /// Axis `k` of a raw value in network units.
    #[inline(always)]
    pub fn to_network(&self, k: usize, raw: f32) -> f32 {
        match self.form {
            ScaleForm::Gain => (raw - self.offset[k]) * self.scale[k],
            ScaleForm::Spread => (raw - self.offset[k]) / self.scale[k],
        }
    }

    /// Axis `k` of a network output as a raw value.
    #[inline(always)]
    pub fn from_network(&self, k: usize, y: f32) -> f32 {
        match self.form {
            ScaleForm::Gain => y / self.scale[k] + self.offset[k],
            ScaleForm::Spread => y * self.scale[k] + self.offset[k],
        }
    }

    /// The two tensors `norm.{name}_offset`, `norm.{name}_scale` of `len` axes.
    pub fn tensor_shapes(name: &str, len: usize) -> [(String, Vec<usize>); 2] {
        [
            (format!("norm.{name}_offset"), vec![len]),
            (format!("norm.{name}_scale"), vec![len]),
        ]
    }
}

/// How a network's inputs and outputs are scaled around it.
#[derive(Clone, Debug, PartialEq)]
pub struct Normalisation {
    /// Raw inputs → network inputs.
    pub input: Affine,
    /// Network outputs → raw outputs.
    pub output: Affine,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Clone, Debug, PartialEq)]
    struct Tiny;

    impl Architecture for Tiny {
        fn model(&self) -> String {
            "tiny".into()
        }
        fn architecture(&self) -> String {
            "dense-2x3".into()
        }
        fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
            let mut v = vec![("net.0.weight".into(), vec![3, 2])];
            v.extend(Affine::tensor_shapes("input", 2));
            v
        }
    }

    fn tiny(version: u64) -> Weights<Tiny> {
        let mut w = Weights {
            spec: Tiny,
            tensors: HashMap::from([("net.0.weight".into(), vec![0.5, -1.0, 2.0, 0.0, 1.5, 3.0])]),
            version,
        };
        w.set_affine(
            "input",
            &Affine {
                offset: vec![0.1, 0.2],
                scale: vec![4.0, 0.5],
                form: ScaleForm::Gain,
            },
        );
        w
    }

    #[test]
    fn round_trips_with_metadata_and_equal_weights_give_equal_bytes() {
        let w = tiny(7);
        let bytes = w.to_safetensors().expect("write");
        assert_eq!(Weights::from_safetensors(&bytes, &Tiny).expect("read"), w);
        for _ in 0..4 {
            assert_eq!(w.to_safetensors().expect("write"), bytes);
        }
        // The digest the hot swap checks is there.
        let offer = runtime_core::swap::offer::inspect(&bytes, None).expect("sealed");
        assert_eq!(offer.version, 7);
        let a = w.affine("input", ScaleForm::Gain, 2).expect("affine");
        assert_eq!(a.to_network(0, 0.35), (0.35 - 0.1) * 4.0);
        assert_eq!(a.from_network(1, 2.0), 2.0 / 0.5 + 0.2);
    }

    #[test]
    fn each_problem_is_named() {
        let w = tiny(1);
        let bytes = w.to_safetensors().expect("write");
        assert!(matches!(
            Weights::from_safetensors(&bytes[..bytes.len() / 2], &Tiny),
            Err(WeightsError::Tensor(TensorError::NotSafetensors(_)))
        ));
        // A file without metadata is refused as ours, read as PyTorch's.
        let plain = safetensors::serialize(
            w.tensors.iter().map(|(n, v)| {
                let shape = if n == "net.0.weight" {
                    vec![3, 2]
                } else {
                    vec![2]
                };
                (
                    n.clone(),
                    safetensors::tensor::TensorView::new(
                        safetensors::Dtype::F32,
                        shape,
                        bytemuck::cast_slice(v),
                    )
                    .expect("view"),
                )
            }),
            None,
        )
        .expect("serialise");
        let e = Weights::from_safetensors(&plain, &Tiny).expect_err("no metadata");
        assert!(matches!(e, WeightsError::Architecture { .. }), "{e}");
        assert!(e.to_string().contains("model `tiny` (dense-2x3)"), "{e}");
        let read = Weights::from_pytorch(&plain, &Tiny).expect("PyTorch's file");
        assert_eq!((read.tensors, read.version), (w.tensors.clone(), 0));
        let mut zero = tiny(1);
        zero.tensors.get_mut("norm.input_scale").expect("scale")[1] = 0.0;
        let bytes = zero.to_safetensors().expect("write");
        assert!(matches!(
            Weights::from_safetensors(&bytes, &Tiny),
            Err(WeightsError::ZeroScale(n)) if n == "norm.input_scale"
        ));
        assert!(matches!(
            zero.affine("input", ScaleForm::Gain, 2),
            Err(WeightsError::ZeroScale(_))
        ));
        let mut short = tiny(1);
        short.tensors.insert("net.0.weight".into(), vec![0.0; 5]);
        assert!(matches!(
            short.to_safetensors(),
            Err(WeightsError::Tensor(TensorError::Shape { .. }))
        ));
        short.tensors.remove("net.0.weight");
        assert!(matches!(
            short.tensor("net.0.weight", 6),
            Err(WeightsError::Tensor(TensorError::Missing { .. }))
        ));
    }

    #[test]
    fn spread_and_gain_invert_each_other() {
        for form in [ScaleForm::Gain, ScaleForm::Spread] {
            let a = Affine {
                offset: vec![0.25],
                scale: vec![0.125],
                form,
            };
            for raw in [-3.0f32, 0.0, 0.25, 7.5] {
                assert_eq!(a.from_network(0, a.to_network(0, raw)), raw, "{form:?}");
            }
        }
    }
}
