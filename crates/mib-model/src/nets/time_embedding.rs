//! The diffusion-step embedding of the rotation UNet: sinusoidal features of the step `t`
//! (Vaswani et al. 2017, as used by Ho et al. 2020), then `Linear(dim, dim)` and ReLU — PyTorch's
//! `time_mlp = Sequential(SinusoidalPositionEmbeddings, Linear, ReLU)`.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

/// Sinusoidal features `[sin(t f_i) …, cos(t f_i) …]` with `f_i = exp(−ln(10000) i / (half − 1))`,
/// `half = dim / 2`, for `i = 0 … half − 1`.
///
/// Computed on the host: the frequencies and the products `t f_i` are rounded to f32 exactly as
/// PyTorch computes them, then sine and cosine are taken in f64 and rounded, so the features do
/// not depend on the backend's vectorised `sin` (whose range reduction differs for `t` near
/// 1000).
pub fn sinusoidal(t: &[f32], dim: usize) -> Vec<f32> {
    let half = dim / 2;
    // PyTorch: freqs = exp(arange(half, f32) * (-ln(10000) / (half - 1))), all in f32.
    let step = if half > 1 {
        (-(10000f64.ln()) / (half - 1) as f64) as f32
    } else {
        0.0
    };
    let freqs: Vec<f32> = (0..half)
        .map(|i| ((i as f32 * step) as f64).exp() as f32)
        .collect();
    let mut out = Vec::with_capacity(t.len() * 2 * half);
    for &ti in t {
        let args: Vec<f64> = freqs.iter().map(|&f| (ti * f) as f64).collect();
        out.extend(args.iter().map(|a| a.sin() as f32));
        out.extend(args.iter().map(|a| a.cos() as f32));
    }
    out
}

/// `time_mlp`: sinusoidal features, then `Linear(dim, dim)` and ReLU.
///
/// PyTorch names its Linear `time_mlp.1` (index 1 of the Sequential); burn's derive cannot name a
/// field `1`, so the Rust path is `time_mlp.linear`. This and the LSTM's per-layer tensors are
/// the only paths that differ from the PyTorch names; the loader maps them.
#[derive(Module, Debug)]
pub struct TimeEmbedding {
    /// PyTorch `time_mlp.1`: weight `[dim, dim]` (stored transposed, burn layout), bias `[dim]`.
    pub linear: Linear,
    /// Embedding width (`time_emb_dim`).
    pub dim: usize,
}

impl TimeEmbedding {
    /// Embeds the diffusion steps.
    ///
    /// # Shapes
    /// - `t`: `[B]` steps (as f32, the integer step of the schedule)
    /// - output: `[B, dim]`
    pub fn forward(&self, t: &[f32], device: &Device) -> Tensor<2> {
        let feats = sinusoidal(t, self.dim);
        let feats: Tensor<2> =
            Tensor::from_data(TensorData::new(feats, [t.len(), self.dim]), device);
        relu(self.linear.forward(feats))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinusoidal_matches_the_formula() {
        let dim = 8;
        let t = [0.0f32, 3.0, 999.0];
        let got = sinusoidal(&t, dim);
        assert_eq!(got.len(), 3 * dim);
        for (b, &tb) in t.iter().enumerate() {
            for i in 0..4 {
                let f = (-(10000f64.ln()) * i as f64 / 3.0).exp();
                let a = tb as f64 * f;
                let row = &got[b * dim..(b + 1) * dim];
                assert!((row[i] as f64 - a.sin()).abs() < 1e-4, "sin t={tb} i={i}");
                assert!(
                    (row[4 + i] as f64 - a.cos()).abs() < 1e-4,
                    "cos t={tb} i={i}"
                );
            }
        }
        // t = 0: sines 0, cosines 1.
        assert_eq!(&got[..4], &[0.0; 4]);
        assert_eq!(&got[4..8], &[1.0; 4]);
    }
}
