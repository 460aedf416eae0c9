//! Reading named `f32` tensors out of a safetensors file, checked against the shape the network
//! expects.
//!
//! Weights arrive from outside the process (a trainer on another host, a file PyTorch wrote), so
//! every problem is an error naming the tensor, never a panic: bytes that are not a safetensors
//! file (truncated, garbage), a missing tensor, another dtype, another shape, NaN or infinity.

use safetensors::{Dtype, SafeTensorError, SafeTensors};

/// Why a tensor could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TensorError {
    /// The bytes are not a readable safetensors file (truncated, garbage, bad offsets).
    #[error("not a safetensors file: {0}")]
    NotSafetensors(#[from] SafeTensorError),
    /// The file holds no tensor of that name.
    #[error("tensor `{name}` is missing")]
    Missing {
        /// The tensor looked for.
        name: String,
    },
    /// The tensor is not `F32`.
    #[error("tensor `{name}` is {found:?}, expected F32")]
    Dtype {
        /// The tensor.
        name: String,
        /// Its dtype in the file.
        found: Dtype,
    },
    /// The tensor has another shape than the network's.
    #[error("tensor `{name}` has shape {found:?}, expected {expected:?}")]
    Shape {
        /// The tensor.
        name: String,
        /// Its shape in the file.
        found: Vec<usize>,
        /// The shape the network needs.
        expected: Vec<usize>,
    },
    /// The tensor holds NaN or infinity.
    #[error("tensor `{name}` holds a non-finite value at flat index {index}")]
    NonFinite {
        /// The tensor.
        name: String,
        /// Where the first one is (row-major).
        index: usize,
    },
}

/// An opened safetensors file: its header parsed and checked, its data borrowed.
pub struct TensorFile<'a> {
    file: SafeTensors<'a>,
    bytes: &'a [u8],
}

impl<'a> TensorFile<'a> {
    /// Parses the header of `bytes`; every offset is checked against the length, so a truncated
    /// file is refused here.
    pub fn open(bytes: &'a [u8]) -> Result<Self, TensorError> {
        Ok(Self {
            file: SafeTensors::deserialize(bytes)?,
            bytes,
        })
    }

    /// The file's metadata (empty where it has none, as in PyTorch's files).
    pub fn metadata(&self) -> std::collections::HashMap<String, String> {
        safetensors::SafeTensors::read_metadata(self.bytes)
            .ok()
            .and_then(|(_, m)| m.metadata().clone())
            .unwrap_or_default()
    }

    /// The names of the tensors in the file, sorted.
    pub fn names(&self) -> Vec<String> {
        let mut names: Vec<String> = self.file.names().into_iter().map(str::to_owned).collect();
        names.sort();
        names
    }

    /// The values (row-major) of the `F32` tensor `name` of shape `expected`, all finite.
    pub fn read(&self, name: &str, expected: &[usize]) -> Result<Vec<f32>, TensorError> {
        let view = self.file.tensor(name).map_err(|e| match e {
            SafeTensorError::TensorNotFound(_) => TensorError::Missing { name: name.into() },
            other => TensorError::NotSafetensors(other),
        })?;
        if view.dtype() != Dtype::F32 {
            return Err(TensorError::Dtype {
                name: name.into(),
                found: view.dtype(),
            });
        }
        if view.shape() != expected {
            return Err(TensorError::Shape {
                name: name.into(),
                found: view.shape().to_vec(),
                expected: expected.to_vec(),
            });
        }
        let values: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(TensorError::NonFinite {
                name: name.into(),
                index,
            });
        }
        Ok(values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(tensors: &[(&str, Dtype, Vec<usize>, Vec<u8>)]) -> Vec<u8> {
        let views = tensors.iter().map(|(name, dtype, shape, data)| {
            (
                *name,
                safetensors::tensor::TensorView::new(*dtype, shape.clone(), data).expect("view"),
            )
        });
        safetensors::serialize(views, None).expect("serialise")
    }

    fn f32_bytes(values: &[f32]) -> Vec<u8> {
        values.iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    #[test]
    fn reads_values_and_names_each_problem() {
        let bytes = file(&[
            (
                "a",
                Dtype::F32,
                vec![2, 2],
                f32_bytes(&[1.0, 2.0, 3.0, 4.0]),
            ),
            ("nan", Dtype::F32, vec![3], f32_bytes(&[0.0, 1.0, f32::NAN])),
            ("inf", Dtype::F32, vec![1], f32_bytes(&[f32::INFINITY])),
            ("half", Dtype::F16, vec![2], vec![0; 4]),
        ]);
        let f = TensorFile::open(&bytes).expect("open");
        assert_eq!(f.names(), ["a", "half", "inf", "nan"]);
        assert_eq!(f.read("a", &[2, 2]).expect("a"), [1.0, 2.0, 3.0, 4.0]);
        assert!(matches!(
            f.read("b", &[2, 2]),
            Err(TensorError::Missing { name }) if name == "b"
        ));
        assert!(matches!(
            f.read("a", &[4]),
            Err(TensorError::Shape { name, found, expected })
                if name == "a" && found == [2, 2] && expected == [4]
        ));
        assert!(matches!(
            f.read("half", &[2]),
            Err(TensorError::Dtype {
                found: Dtype::F16,
                ..
            })
        ));
        assert!(matches!(
            f.read("nan", &[3]),
            Err(TensorError::NonFinite { name, index: 2 }) if name == "nan"
        ));
        assert!(matches!(
            f.read("inf", &[1]),
            Err(TensorError::NonFinite { index: 0, .. })
        ));
        let message = f.read("a", &[4]).expect_err("shape").to_string();
        assert!(
            message.contains("`a`") && message.contains("[2, 2]"),
            "{message}"
        );
    }

    #[test]
    fn truncated_or_garbage_bytes_are_errors_not_panics() {
        let bytes = file(&[("w", Dtype::F32, vec![4, 3], f32_bytes(&[0.5; 12]))]);
        for len in 0..bytes.len() {
            assert!(
                matches!(
                    TensorFile::open(&bytes[..len]),
                    Err(TensorError::NotSafetensors(_))
                ),
                "prefix of {len} bytes"
            );
        }
        // Every single corrupted byte: an error or (in the data) other values, never a panic.
        for i in 0..bytes.len() {
            for flip in [0x01, 0x80, 0xff] {
                let mut bad = bytes.clone();
                bad[i] ^= flip;
                if let Ok(f) = TensorFile::open(&bad) {
                    let _ = f.read("w", &[4, 3]);
                }
            }
        }
        assert!(TensorFile::open(b"not a safetensors file at all").is_err());
        assert!(TensorFile::open(&[0xff; 64]).is_err());
    }
}
