//! TEMPORARY: stands in for the kernel dispatch of the `packed` branch until it is merged.
use burn::tensor::Tensor;

use crate::bundle::Bundle;
use crate::error::{Error, Result};
use crate::kernels::Kernels;

impl Bundle {
    /// UNet forward on the chosen kernels.
    pub fn unet_forward(&self, x: Tensor<3>, t: &[f32], kernels: Kernels) -> Tensor<3> {
        self.unet.forward_kernels(x, t, kernels)
    }

    /// LSTM forward on the chosen kernels.
    pub fn lstm_forward(&self, input: Tensor<3>, kernels: Kernels) -> Result<Tensor<3>> {
        let lstm = self.lstm.as_ref().ok_or_else(|| Error::Config {
            what: "lstm",
            message: "the bundle has no position LSTM".into(),
        })?;
        Ok(lstm.forward_kernels(input, kernels))
    }
}
