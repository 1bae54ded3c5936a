//! The one place where [`Kernels`] is chosen: [`Bundle`]'s network entry points run the reference
//! modules ([`Bundle::unet`], [`Bundle::lstm`], burn's ops) for [`Kernels::Burn`] and the packed
//! copies built from them when the bundle loads (`unet_packed.rs`, `lstm_packed.rs`, mib's CPU
//! kernels) for [`Kernels::Mib`]. The samplers, the [`Inbetweener`](crate::Inbetweener), the
//! golden tests and the benchmarks all call the networks through these methods.

use std::sync::Arc;

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use crate::bundle::Bundle;
use crate::error::{Error, Result};
use crate::kernels::Kernels;
use crate::lstm::{GateOrder, PositionLstm};
use crate::lstm_packed::PackedLstm;
use crate::unet::{SimpleUnet, UnetTrace};
use crate::unet_packed::PackedUnet;

/// A bundle's networks packed for [`Kernels::Mib`], built from its reference modules. They live
/// in host memory whatever the backend, so the bundle on another backend shares them
/// ([`Bundle::to_device`]).
#[derive(Debug, Clone)]
pub(crate) struct Packed {
    unet: Arc<PackedUnet>,
    lstm: Option<Arc<PackedLstm>>,
}

impl Packed {
    /// Packs `unet` and, if there is one, `lstm`.
    pub(crate) fn new(unet: &SimpleUnet, lstm: Option<&PositionLstm>) -> Result<Self> {
        Ok(Self {
            unet: Arc::new(PackedUnet::pack(unet)?),
            lstm: lstm.map(PackedLstm::pack).transpose()?.map(Arc::new),
        })
    }
}

fn no_lstm() -> Error {
    Error::Config {
        what: "lstm",
        message: "the bundle has no position LSTM (its metadata's \"lstm\" is null)".into(),
    }
}

impl Bundle {
    /// The rotation UNet's prediction (ε or `x̂_0`, see [`UnetConfig::prediction`]) on the chosen
    /// implementation: [`Kernels::Burn`] runs [`SimpleUnet::forward`], [`Kernels::Mib`] the
    /// packed network, with the time conditioning of each diffusion step computed once per
    /// bundle and cached.
    ///
    /// # Shapes
    /// - `x`: `[B, C_in, N]`, the assembled input (see
    ///   [`assemble_input`](crate::unet::assemble_input)), `C_in = config.in_channels()`,
    ///   `N = config.window`
    /// - `t`: `B` diffusion steps (the integer step as f32)
    /// - output: `[B, J*6, N]`
    ///
    /// # Panics
    /// If `x` does not have `C_in` channels or `t.len() != B`.
    ///
    /// [`UnetConfig::prediction`]: crate::UnetConfig::prediction
    pub fn unet_forward(&self, x: Tensor<3>, t: &[f32], kernels: Kernels) -> Tensor<3> {
        match kernels {
            Kernels::Mib => self.packed.unet.forward(x, t),
            Kernels::Burn => self.unet.forward(x, t),
        }
    }

    /// [`Bundle::unet_forward`] recording every intermediate activation (golden tests). With
    /// [`Kernels::Mib`] the 1×1 head is run unfolded, to record its output, and the time
    /// conditioning is computed afresh rather than read from the cache.
    ///
    /// # Shapes
    /// As [`Bundle::unet_forward`].
    pub fn unet_trace(&self, x: Tensor<3>, t: &[f32], kernels: Kernels) -> UnetTrace {
        match kernels {
            Kernels::Mib => self.packed.unet.trace(x, t),
            Kernels::Burn => self.unet.forward_trace(x, t),
        }
    }

    /// The position LSTM's prediction on the chosen implementation: [`Kernels::Burn`] runs
    /// [`PositionLstm::forward`], [`Kernels::Mib`] the recurrence on the host (one GEMM for the
    /// input projections of a layer, one vector–matrix product and one fused gate pass per step).
    /// Fails with [`Error::Config`] when the bundle has no LSTM.
    ///
    /// # Shapes
    /// - input: `[B, J*3, N]`, as [`PositionLstm::forward`]
    /// - output: `[B, J*3, N]`
    pub fn lstm_forward(&self, input: Tensor<3>, kernels: Kernels) -> Result<Tensor<3>> {
        match kernels {
            Kernels::Mib => Ok(self
                .packed
                .lstm
                .as_ref()
                .ok_or_else(no_lstm)?
                .forward(input)),
            Kernels::Burn => Ok(self.lstm.as_ref().ok_or_else(no_lstm)?.forward(input)),
        }
    }

    /// This bundle on `device`: the reference modules copied there, the packed networks (host
    /// memory) shared with `self`, not packed again. [`Kernels::Mib`] computes the time
    /// conditioning with the time MLPs of the device the bundle was loaded on.
    pub fn to_device(&self, device: &Device) -> Bundle {
        Bundle {
            meta: self.meta.clone(),
            unet: self.unet.clone().to_device(device),
            lstm: self.lstm.clone().map(|l| l.to_device(device)),
            schedule: self.schedule.clone(),
            packed: self.packed.clone(),
        }
    }

    /// The same bundle with its LSTM reading the packed gates in `order`, on both
    /// implementations ([`PositionLstm::with_gate_order`], then packed again). Only for proving
    /// that the golden tests detect a wrong gate layout; a loaded bundle is always in
    /// [`TORCH_GATE_ORDER`](crate::lstm::TORCH_GATE_ORDER). Fails with [`Error::Config`] when the
    /// bundle has no LSTM.
    pub fn with_lstm_gate_order(mut self, order: GateOrder) -> Result<Self> {
        let lstm = self.lstm.take().ok_or_else(no_lstm)?.with_gate_order(order);
        self.packed.lstm = Some(Arc::new(PackedLstm::pack(&lstm)?));
        self.lstm = Some(lstm);
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::bundle::tests::{small_bundle_bytes, small_meta};
    use crate::lstm::Gate;
    use crate::weights::to_host;
    use burn::tensor::TensorData;

    fn random(shape: [usize; 3], seed: u64, device: &Device) -> Tensor<3> {
        let n = shape.iter().product();
        Tensor::from_data(
            TensorData::new(crate::rng::Rng::new(seed).normals_f32(n), shape),
            device,
        )
    }

    fn max_diff(a: Tensor<3>, b: Tensor<3>) -> f32 {
        let (a, b) = (to_host(a).expect("f32"), to_host(b).expect("f32"));
        crate::kernels::max_abs_diff(&a.data, &b.data)
    }

    #[test]
    fn both_kernels_compute_the_same_networks() {
        let device = Backend::Flex.device();
        let bundle =
            Bundle::from_bytes(&small_bundle_bytes(&small_meta(true)), &device).expect("loads");
        let cfg = bundle.unet.config().clone();
        let x = random([2, cfg.in_channels(), cfg.window], 1, &device);
        let t = [5.0, 17.0];
        let burn = bundle.unet_forward(x.clone(), &t, Kernels::Burn);
        let mib = bundle.unet_forward(x.clone(), &t, Kernels::Mib);
        assert!(max_diff(burn.clone(), mib.clone()) < 1e-4);
        for kernels in Kernels::ALL {
            let tr = bundle.unet_trace(x.clone(), &t, kernels);
            assert!(max_diff(tr.output, burn.clone()) < 1e-4, "{kernels}");
        }
        let input = random([2, 3 * cfg.n_joints, cfg.window], 2, &device);
        let burn = bundle
            .lstm_forward(input.clone(), Kernels::Burn)
            .expect("has an LSTM");
        let mib = bundle
            .lstm_forward(input.clone(), Kernels::Mib)
            .expect("has an LSTM");
        assert!(max_diff(burn.clone(), mib) < 1e-5);

        // A wrong gate order reaches both implementations.
        let order = GateOrder::new([Gate::Forget, Gate::Input, Gate::Cell, Gate::Output])
            .expect("a permutation");
        let wrong = bundle.with_lstm_gate_order(order).expect("has an LSTM");
        for kernels in Kernels::ALL {
            let got = wrong
                .lstm_forward(input.clone(), kernels)
                .expect("has an LSTM");
            assert!(max_diff(got, burn.clone()) > 1e-4, "{kernels}");
        }
    }

    #[test]
    fn a_bundle_without_an_lstm_says_so() {
        let device = Backend::Flex.device();
        let bundle =
            Bundle::from_bytes(&small_bundle_bytes(&small_meta(false)), &device).expect("loads");
        let input = Tensor::<3>::zeros([1, 9, 50], &device);
        for kernels in Kernels::ALL {
            let e = bundle
                .lstm_forward(input.clone(), kernels)
                .expect_err("no LSTM");
            assert!(e.to_string().contains("no position LSTM"), "{e}");
        }
        let order = GateOrder::new([Gate::Forget, Gate::Input, Gate::Cell, Gate::Output])
            .expect("a permutation");
        assert!(bundle.with_lstm_gate_order(order).is_err());
    }
}
