//! Reading named tensors out of a safetensors file into burn parameters, with the checks that
//! make a bad bundle fail loudly: every tensor a network asks for must exist with exactly the
//! expected shape, and every tensor in the file must be asked for by some network.
//!
//! # Layout surgery
//! PyTorch stores the matrix of a `y = x Wᵀ` layer (Linear, the LSTM's `weight_ih`/`weight_hh`)
//! as `[out, in]`; burn's modules hold `[in, out]` and compute `y = x W`. The one function that
//! moves a matrix between the two layouts is the crate-internal `transpose`:
//! [`Weights::transposed`] applies it at load time, and mib's packed UNet (`unet_packed.rs`)
//! applies it once more when it packs the per-frame Linear back into the `[out, in]` its kernels
//! read. Every other tensor (Conv1d,
//! ConvTranspose1d, BatchNorm, biases) has the same layout in both and is copied as stored. The
//! LSTM's gate blocks are not reordered: they stay packed in PyTorch's order and are read through
//! [`GateOrder`](crate::lstm::GateOrder).

use std::collections::{BTreeMap, BTreeSet, HashMap};

use burn::module::Param;
use burn::nn::conv::{Conv1d, ConvTranspose1d};
use burn::nn::{Linear, PaddingConfig1d};
use burn::tensor::{Device, Tensor, TensorData};
use safetensors::{Dtype, SafeTensors};

use crate::error::{Error, Result};

/// One tensor read from the file, upcast to f32, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct HostTensor {
    /// Dimensions, outermost first.
    pub shape: Vec<usize>,
    /// Elements in row-major order.
    pub data: Vec<f32>,
}

/// The tensors of a safetensors file by name, plus its `__metadata__` map.
///
/// Tensors are taken out by the network loaders; [`Weights::finish`] then reports every tensor
/// nobody took.
#[derive(Debug)]
pub struct Weights {
    tensors: BTreeMap<String, HostTensor>,
    skipped: BTreeMap<String, String>,
    taken: BTreeSet<String>,
    metadata: HashMap<String, String>,
    device: Device,
}

impl Weights {
    /// Parses safetensors bytes. F32, F16 and BF16 tensors are read (the last two upcast to f32);
    /// tensors of other dtypes are kept aside and reported by [`Weights::take`] if asked for.
    /// Non-finite values are rejected here, naming the tensor.
    pub fn from_bytes(bytes: &[u8], device: &Device) -> Result<Self> {
        let (_, header) =
            SafeTensors::read_metadata(bytes).map_err(|e| Error::Safetensors(e.to_string()))?;
        let metadata = header.metadata().clone().unwrap_or_default();
        let st = SafeTensors::deserialize(bytes).map_err(|e| Error::Safetensors(e.to_string()))?;
        let mut tensors = BTreeMap::new();
        let mut skipped = BTreeMap::new();
        for (name, view) in st.iter() {
            let raw = view.data();
            let data: Vec<f32> = match view.dtype() {
                Dtype::F32 => raw
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect(),
                Dtype::F16 => raw
                    .chunks_exact(2)
                    .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
                    .collect(),
                Dtype::BF16 => raw
                    .chunks_exact(2)
                    .map(|b| half::bf16::from_le_bytes([b[0], b[1]]).to_f32())
                    .collect(),
                other => {
                    skipped.insert(name.to_string(), format!("{other:?}"));
                    continue;
                }
            };
            if let Some(index) = data.iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFinite {
                    name: name.to_string(),
                    index,
                });
            }
            tensors.insert(
                name.to_string(),
                HostTensor {
                    shape: view.shape().to_vec(),
                    data,
                },
            );
        }
        Ok(Self {
            tensors,
            skipped,
            taken: BTreeSet::new(),
            metadata,
            device: device.clone(),
        })
    }

    /// Builds a tensor map directly (tests, synthetic models).
    pub fn from_tensors(
        tensors: impl IntoIterator<Item = (String, HostTensor)>,
        metadata: HashMap<String, String>,
        device: &Device,
    ) -> Self {
        Self {
            tensors: tensors.into_iter().collect(),
            skipped: BTreeMap::new(),
            taken: BTreeSet::new(),
            metadata,
            device: device.clone(),
        }
    }

    /// The device tensors are created on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The safetensors `__metadata__` map (JSON documents stored as strings).
    pub fn metadata(&self) -> &HashMap<String, String> {
        &self.metadata
    }

    /// Names of all readable tensors, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// Takes the tensor `name`, checking that its shape is exactly `expected`.
    pub fn take(&mut self, name: &str, expected: &[usize]) -> Result<&HostTensor> {
        let Some(t) = self.tensors.get(name) else {
            if let Some(dtype) = self.skipped.get(name) {
                return Err(Error::TensorDtype {
                    name: name.to_string(),
                    dtype: dtype.clone(),
                });
            }
            return Err(Error::MissingTensor {
                name: name.to_string(),
                expected: expected.to_vec(),
            });
        };
        if t.shape != expected {
            return Err(Error::TensorShape {
                name: name.to_string(),
                expected: expected.to_vec(),
                found: t.shape.clone(),
            });
        }
        self.taken.insert(name.to_string());
        Ok(t)
    }

    /// Takes `name` as a burn tensor of rank `D` with shape `expected`.
    pub fn tensor<const D: usize>(
        &mut self,
        name: &str,
        expected: [usize; D],
    ) -> Result<Tensor<D>> {
        let device = self.device.clone();
        let t = self.take(name, &expected)?;
        Ok(Tensor::from_data(
            TensorData::new(t.data.clone(), expected),
            &device,
        ))
    }

    /// Takes `name` as a parameter of rank `D` with shape `expected`.
    pub fn param<const D: usize>(
        &mut self,
        name: &str,
        expected: [usize; D],
    ) -> Result<Param<Tensor<D>>> {
        Ok(Param::from_tensor(self.tensor(name, expected)?))
    }

    /// Takes a PyTorch `nn.Linear` (`{prefix}.weight [out, in]`, `{prefix}.bias [out]`) as a burn
    /// [`Linear`].
    ///
    /// **Layout surgery:** PyTorch stores the weight as `[out, in]` and computes `x Wᵀ + b`; burn
    /// stores `[in, out]` and computes `x W + b`. The weight is transposed at load time by
    /// [`Weights::transposed`] (see the module docs).
    pub fn linear(&mut self, prefix: &str, d_in: usize, d_out: usize) -> Result<Linear> {
        let weight = self.transposed(&format!("{prefix}.weight"), [d_out, d_in])?;
        let bias = self.param(&format!("{prefix}.bias"), [d_out])?;
        Ok(Linear {
            weight,
            bias: Some(bias),
        })
    }

    /// Takes the PyTorch matrix `name` of shape `[rows, cols]` (a `y = x Wᵀ` weight: Linear, or
    /// an LSTM's packed `weight_ih`/`weight_hh`) and returns it transposed, `[cols, rows]`,
    /// contiguous, for burn's `y = x W`.
    ///
    /// **Layout surgery:** the PyTorch-to-burn step of the module docs, through `transpose`.
    /// (The LSTM's gate blocks are not reordered: they stay packed in PyTorch's order.)
    pub fn transposed(&mut self, name: &str, [rows, cols]: [usize; 2]) -> Result<Param<Tensor<2>>> {
        let device = self.device.clone();
        let t = self.take(name, &[rows, cols])?;
        let data = transpose(&t.data, rows, cols);
        Ok(Param::from_tensor(Tensor::from_data(
            TensorData::new(data, [cols, rows]),
            &device,
        )))
    }

    /// Takes a PyTorch `nn.Conv1d` (`weight [out, in, k]`, `bias [out]`; same layout in burn) with
    /// symmetric zero padding `padding`.
    pub fn conv1d(
        &mut self,
        prefix: &str,
        [c_in, c_out, kernel]: [usize; 3],
        stride: usize,
        padding: usize,
    ) -> Result<Conv1d> {
        Ok(Conv1d {
            weight: self.param(&format!("{prefix}.weight"), [c_out, c_in, kernel])?,
            bias: Some(self.param(&format!("{prefix}.bias"), [c_out])?),
            stride,
            kernel_size: kernel,
            dilation: 1,
            groups: 1,
            padding: PaddingConfig1d::Explicit(padding, padding),
        })
    }

    /// Takes a PyTorch `nn.ConvTranspose1d` (`weight [in, out, k]`, `bias [out]`; same layout in
    /// burn).
    pub fn conv_transpose1d(
        &mut self,
        prefix: &str,
        [c_in, c_out, kernel]: [usize; 3],
        stride: usize,
        padding: usize,
    ) -> Result<ConvTranspose1d> {
        Ok(ConvTranspose1d {
            weight: self.param(&format!("{prefix}.weight"), [c_in, c_out, kernel])?,
            bias: Some(self.param(&format!("{prefix}.bias"), [c_out])?),
            stride,
            kernel_size: kernel,
            dilation: 1,
            groups: 1,
            padding,
            padding_out: 0,
            channels: [c_in, c_out],
        })
    }

    /// Fails with [`Error::UnusedTensors`] if any tensor was not taken, except those for which
    /// `ignore` returns true (golden fixtures keep their case tensors beside the weights).
    pub fn finish(self, ignore: impl Fn(&str) -> bool) -> Result<()> {
        let names: Vec<String> = self
            .tensors
            .keys()
            .chain(self.skipped.keys())
            .filter(|n| !self.taken.contains(*n) && !ignore(n))
            .cloned()
            .collect();
        if names.is_empty() {
            Ok(())
        } else {
            Err(Error::UnusedTensors { names })
        }
    }
}

/// The row-major `[cols, rows]` transpose of the row-major `[rows, cols]` matrix `m`: the one
/// conversion between PyTorch's `[out, in]` and burn's `[in, out]` matrices (both directions; see
/// the module docs). An exact copy, no arithmetic.
///
/// # Panics
/// If `m.len() != rows * cols`.
pub(crate) fn transpose(m: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    assert_eq!(m.len(), rows * cols, "transpose: matrix size");
    let mut out = vec![0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = m[r * cols + c];
        }
    }
    out
}

/// Deterministic pseudo-random tensors for every `(name, shape)` (values in ±`scale`), used to
/// build synthetic models in tests and benchmarks; BatchNorm variances (names ending in
/// `running_var`) are made positive.
pub fn synthetic_tensors(
    shapes: &[(String, Vec<usize>)],
    seed: u64,
    scale: f32,
) -> Vec<(String, HostTensor)> {
    let mut rng = crate::rng::Rng::new(seed);
    shapes
        .iter()
        .map(|(name, shape)| {
            let n = shape.iter().product();
            let positive = name.ends_with("running_var");
            let data = (0..n)
                .map(|_| {
                    let u = rng.next_f64() as f32;
                    if positive {
                        0.5 + u
                    } else {
                        (2.0 * u - 1.0) * scale
                    }
                })
                .collect();
            (
                name.clone(),
                HostTensor {
                    shape: shape.clone(),
                    data,
                },
            )
        })
        .collect()
}

/// Reads a rank-`D` tensor back to the host as `(shape, data)`.
pub fn to_host<const D: usize>(t: Tensor<D>) -> Result<HostTensor> {
    let shape = t.dims().to_vec();
    let data = t
        .into_data()
        .try_into_vec::<f32>()
        .map_err(|e| Error::Backend(format!("{e:?}")))?;
    Ok(HostTensor { shape, data })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;

    #[test]
    fn transposed_turns_pytorch_out_in_into_burn_in_out() {
        // PyTorch `[out = 2, in = 3]`: row o holds the weights of output o.
        let torch = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let device = Backend::Flex.device();
        let tensor = HostTensor {
            shape: vec![2, 3],
            data: torch.clone(),
        };
        let mut w = Weights::from_tensors([("w".to_string(), tensor)], HashMap::new(), &device);
        let burn = to_host(w.transposed("w", [2, 3]).expect("present").val()).expect("f32");
        assert_eq!(burn.shape, vec![3, 2]);
        assert_eq!(burn.data, vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
        // And back: the packed UNet's direction.
        assert_eq!(transpose(&burn.data, 3, 2), torch);
    }
}
