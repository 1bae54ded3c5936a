//! Shared helpers for mib's cross-crate tests: reading the golden fixtures that the seeded
//! PyTorch reference writes to `tests/golden/` (FORMATS.md §3), and comparing tensors with a
//! report of the worst element and its index.

use std::fmt;
use std::path::PathBuf;

use mib_model::burn::tensor::{Device, Tensor, TensorData};
use mib_model::weights::{HostTensor, Weights};
use mib_model::{Bundle, Result as ModelResult};

/// The folder holding the golden fixtures.
pub fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("golden")
}

/// One golden fixture: a model bundle plus `golden.*` case tensors.
pub struct Golden {
    /// File stem, e.g. `unet_angles`.
    pub name: String,
    bytes: Vec<u8>,
}

impl Golden {
    /// Reads `tests/golden/{name}.safetensors`.
    ///
    /// # Panics
    /// If the file is missing (the fixtures are committed; `cargo xtask golden` rewrites them).
    pub fn open(name: &str) -> Self {
        let path = golden_dir().join(format!("{name}.safetensors"));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| {
            panic!(
                "golden fixture {} is unreadable ({e}); regenerate with `cargo xtask golden`",
                path.display()
            )
        });
        Self {
            name: name.to_string(),
            bytes,
        }
    }

    /// The raw safetensors bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The fixture's model bundle on `device`; the `golden.*` tensors are the only ones allowed
    /// to stay unused.
    pub fn bundle(&self, device: &Device) -> ModelResult<Bundle> {
        let w = Weights::from_bytes(&self.bytes, device)?;
        Bundle::from_weights(w, |n| n.starts_with("golden."))
    }

    fn safetensors(&self) -> safetensors::SafeTensors<'_> {
        safetensors::SafeTensors::deserialize(&self.bytes)
            .unwrap_or_else(|e| panic!("{}: not a safetensors file: {e}", self.name))
    }

    /// Whether the case tensor `golden.{key}` exists.
    pub fn has(&self, key: &str) -> bool {
        self.safetensors().tensor(&format!("golden.{key}")).is_ok()
    }

    /// The F32 case tensor `golden.{key}` on the host.
    ///
    /// # Panics
    /// If it is missing or not F32.
    pub fn host(&self, key: &str) -> HostTensor {
        let name = format!("golden.{key}");
        let st = self.safetensors();
        let view = st
            .tensor(&name)
            .unwrap_or_else(|e| panic!("{}: no tensor {name}: {e}", self.name));
        assert_eq!(
            view.dtype(),
            safetensors::Dtype::F32,
            "{}: {name} is not F32",
            self.name
        );
        let data = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        HostTensor {
            shape: view.shape().to_vec(),
            data,
        }
    }

    /// The I64 scalar case tensor `golden.{key}`.
    ///
    /// # Panics
    /// If it is missing or not an I64 scalar.
    pub fn scalar_i64(&self, key: &str) -> i64 {
        let name = format!("golden.{key}");
        let st = self.safetensors();
        let view = st
            .tensor(&name)
            .unwrap_or_else(|e| panic!("{}: no tensor {name}: {e}", self.name));
        assert_eq!(view.dtype(), safetensors::Dtype::I64, "{name} is not I64");
        let b = view.data();
        assert_eq!(b.len(), 8, "{name} is not a scalar");
        i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
    }

    /// The case tensor `golden.{key}` as a rank-`D` burn tensor on `device`.
    ///
    /// # Panics
    /// If it is missing or does not have rank `D`.
    pub fn tensor<const D: usize>(&self, key: &str, device: &Device) -> Tensor<D> {
        to_tensor(&self.host(key), device)
    }
}

/// A host tensor as a rank-`D` burn tensor.
///
/// # Panics
/// If its rank is not `D`.
pub fn to_tensor<const D: usize>(t: &HostTensor, device: &Device) -> Tensor<D> {
    assert_eq!(
        t.shape.len(),
        D,
        "rank {} tensor read as rank {D}",
        t.shape.len()
    );
    Tensor::from_data(TensorData::new(t.data.clone(), t.shape.clone()), device)
}

/// A rank-`D` burn tensor read back to the host.
///
/// # Panics
/// If the backend cannot read it back.
pub fn host<const D: usize>(t: Tensor<D>) -> HostTensor {
    mib_model::weights::to_host(t).expect("the CPU backends read tensors back")
}

/// The result of comparing two tensors element by element.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Largest absolute difference (NaN anywhere counts as infinite).
    pub max_abs: f32,
    /// Multi-dimensional index of that element.
    pub index: Vec<usize>,
    /// The value found there.
    pub got: f32,
    /// The value expected there.
    pub want: f32,
}

impl fmt::Display for Comparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "max |got − want| = {:.3e} at {:?} (got {}, want {})",
            self.max_abs, self.index, self.got, self.want
        )
    }
}

/// Compares `got` with `want`; `Err` describes a shape mismatch.
pub fn compare(got: &HostTensor, want: &HostTensor) -> Result<Comparison, String> {
    if got.shape != want.shape {
        return Err(format!("shape {:?}, expected {:?}", got.shape, want.shape));
    }
    let mut worst = Comparison {
        max_abs: 0.0,
        index: vec![0; want.shape.len()],
        got: got.data.first().copied().unwrap_or(0.0),
        want: want.data.first().copied().unwrap_or(0.0),
    };
    let mut worst_flat = 0;
    for (i, (&g, &w)) in got.data.iter().zip(&want.data).enumerate() {
        let d = if g.is_nan() || w.is_nan() {
            f32::INFINITY
        } else {
            (g - w).abs()
        };
        if d > worst.max_abs {
            worst.max_abs = d;
            worst.got = g;
            worst.want = w;
            worst_flat = i;
        }
    }
    let mut rem = worst_flat;
    for (k, &dim) in want.shape.iter().enumerate().rev() {
        worst.index[k] = rem % dim.max(1);
        rem /= dim.max(1);
    }
    Ok(worst)
}

/// Asserts that `got` and `want` have the same shape and differ by at most `atol` everywhere;
/// returns the largest difference. The panic message names the tensor, the worst element and
/// its index.
///
/// # Panics
/// On a shape mismatch or a difference above `atol`.
pub fn assert_close(name: &str, got: &HostTensor, want: &HostTensor, atol: f32) -> f32 {
    match compare(got, want) {
        Err(e) => panic!("{name}: {e}"),
        Ok(c) if c.max_abs <= atol => c.max_abs,
        Ok(c) => panic!("{name}: {c} exceeds atol {atol:e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(shape: &[usize], data: &[f32]) -> HostTensor {
        HostTensor {
            shape: shape.to_vec(),
            data: data.to_vec(),
        }
    }

    #[test]
    fn compare_reports_the_worst_element_and_its_index() {
        let want = t(&[2, 3], &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        let got = t(&[2, 3], &[0.0, 1.1, 2.0, 3.0, 4.5, 5.0]);
        let c = compare(&got, &want).expect("same shape");
        assert_eq!(c.index, vec![1, 1]);
        assert!((c.max_abs - 0.5).abs() < 1e-6);
        assert!(compare(&t(&[6], &want.data), &want).is_err());
        let nan = t(&[2, 3], &[0.0, 1.0, f32::NAN, 3.0, 4.0, 5.0]);
        assert_eq!(compare(&nan, &want).expect("same shape").index, vec![0, 2]);
    }

    #[test]
    #[should_panic(expected = "x: max |got − want| = 5.000e-1 at [1, 1]")]
    fn assert_close_fails_with_the_location() {
        let want = t(&[2, 3], &[0.0; 6]);
        let got = t(&[2, 3], &[0.0, 0.0, 0.0, 0.0, 0.5, 0.0]);
        assert_close("x", &got, &want, 1e-4);
    }
}
