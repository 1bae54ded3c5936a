//! The one place where [`Kernels`] is chosen: a bundle's networks, the reference modules
//! ([`SimpleUnet`], [`PositionLstm`], burn's ops) for [`Kernels::Burn`] and the packed copies
//! built from them when the bundle loads (`unet_packed.rs`, `lstm_packed.rs`, mib's CPU kernels)
//! for [`Kernels::Mib`]. [`Bundle`](crate::Bundle)'s network entry points
//! ([`Bundle::unet_forward`](crate::Bundle::unet_forward) and the others) call these; the
//! samplers, the [`Inbetweener`](crate::Inbetweener), the golden tests and the benchmarks all
//! call the networks through them.

use std::sync::Arc;

use burn::module::Module;
use burn::tensor::{Device, Tensor};

use crate::error::{Error, Result};
use crate::fast::kernels::Kernels;
use crate::fast::lstm_packed::PackedLstm;
use crate::fast::unet_packed::PackedUnet;
use crate::nets::lstm::{GateOrder, PositionLstm};
use crate::nets::unet::{SimpleUnet, UnetTrace};

/// A bundle's networks: the reference modules on one device and their packed copies, which
/// live in host memory whatever the backend, so that the networks on another device share them
/// ([`Networks::to_device`]).
#[derive(Debug)]
pub(crate) struct Networks {
    unet: SimpleUnet,
    lstm: Option<PositionLstm>,
    packed_unet: Arc<PackedUnet>,
    packed_lstm: Option<Arc<PackedLstm>>,
}

fn no_lstm() -> Error {
    Error::Config {
        what: "lstm",
        message: "the bundle has no position LSTM (its metadata's \"lstm\" is null)".into(),
    }
}

impl Networks {
    /// `unet` and, if there is one, `lstm`, packed for [`Kernels::Mib`].
    pub(crate) fn new(unet: SimpleUnet, lstm: Option<PositionLstm>) -> Result<Self> {
        Ok(Self {
            packed_unet: Arc::new(PackedUnet::pack(&unet)?),
            packed_lstm: lstm
                .as_ref()
                .map(PackedLstm::pack)
                .transpose()?
                .map(Arc::new),
            unet,
            lstm,
        })
    }

    /// The reference UNet.
    pub(crate) fn unet(&self) -> &SimpleUnet {
        &self.unet
    }

    /// The reference LSTM, if there is one.
    pub(crate) fn lstm(&self) -> Option<&PositionLstm> {
        self.lstm.as_ref()
    }

    /// See [`Bundle::unet_forward`](crate::Bundle::unet_forward).
    pub(crate) fn unet_forward(&self, x: Tensor<3>, t: &[f32], kernels: Kernels) -> Tensor<3> {
        match kernels {
            Kernels::Mib => self.packed_unet.forward(x, t),
            Kernels::Burn => self.unet.forward(x, t),
        }
    }

    /// See [`Bundle::unet_trace`](crate::Bundle::unet_trace).
    pub(crate) fn unet_trace(&self, x: Tensor<3>, t: &[f32], kernels: Kernels) -> UnetTrace {
        match kernels {
            Kernels::Mib => self.packed_unet.trace(x, t),
            Kernels::Burn => self.unet.forward_trace(x, t),
        }
    }

    /// See [`Bundle::lstm_forward`](crate::Bundle::lstm_forward).
    pub(crate) fn lstm_forward(&self, input: Tensor<3>, kernels: Kernels) -> Result<Tensor<3>> {
        let lstm = self.lstm.as_ref().ok_or_else(no_lstm)?;
        let [b, c, n] = input.dims();
        let channels = 3 * lstm.config().n_joints;
        if c != channels || b == 0 || n == 0 {
            return Err(Error::Config {
                what: "lstm",
                message: format!(
                    "the input is [{b}, {c}, {n}]; the LSTM takes [B, {channels}, N] with B and N \
                     at least 1"
                ),
            });
        }
        match kernels {
            Kernels::Mib => Ok(self
                .packed_lstm
                .as_ref()
                .ok_or_else(no_lstm)?
                .forward(input)),
            Kernels::Burn => Ok(lstm.forward(input)),
        }
    }

    /// These networks on `device`: the reference modules copied there, the packed ones shared.
    pub(crate) fn to_device(&self, device: &Device) -> Self {
        Self {
            unet: self.unet.clone().to_device(device),
            lstm: self.lstm.clone().map(|l| l.to_device(device)),
            packed_unet: Arc::clone(&self.packed_unet),
            packed_lstm: self.packed_lstm.clone(),
        }
    }

    /// See [`Bundle::with_lstm_gate_order`](crate::Bundle::with_lstm_gate_order).
    pub(crate) fn with_lstm_gate_order(mut self, order: GateOrder) -> Result<Self> {
        let lstm = self.lstm.take().ok_or_else(no_lstm)?.with_gate_order(order);
        self.packed_lstm = Some(Arc::new(PackedLstm::pack(&lstm)?));
        self.lstm = Some(lstm);
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Bundle;
    use crate::backend::Backend;
    use crate::model::bundle::tests::{small_bundle_bytes, small_meta};
    use crate::nets::lstm::Gate;
    use crate::nets::weights::to_host;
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
        crate::fast::kernels::max_abs_diff(&a.data, &b.data)
    }

    #[test]
    fn both_kernels_compute_the_same_networks() {
        let device = Backend::Flex.device();
        let bundle =
            Bundle::from_bytes(&small_bundle_bytes(&small_meta(true)), &device).expect("loads");
        let cfg = bundle.unet().config().clone();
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

    #[test]
    fn an_lstm_input_of_another_shape_is_an_error() {
        let device = Backend::Flex.device();
        let bundle =
            Bundle::from_bytes(&small_bundle_bytes(&small_meta(true)), &device).expect("loads");
        // The small bundle has 3 joints: [B, 9, N].
        for shape in [[1, 8, 50], [0, 9, 50], [1, 9, 0]] {
            for kernels in Kernels::ALL {
                let e = bundle
                    .lstm_forward(Tensor::<3>::zeros(shape, &device), kernels)
                    .expect_err("a wrong shape");
                assert!(e.to_string().contains("the LSTM takes [B, 9, N]"), "{e}");
            }
        }
        let ok = bundle.lstm_forward(Tensor::<3>::zeros([2, 9, 50], &device), Kernels::Mib);
        assert_eq!(ok.expect("its shape").dims(), [2, 9, 50]);
    }
}
