//! The position model "PositionLSTM" of the report (REFERENCE.md): a multi-layer LSTM that
//! matches `torch.nn.LSTM(input_size = window, hidden, num_layers, batch_first = True)`, run over
//! the `J*3` translation channels as its sequence, then `Linear(hidden, window)`.
//!
//! # Gate layout
//! PyTorch packs the four gates of a layer into one `[4H, ·]` matrix and one `[4H]` bias, in
//! the order **input, forget, cell (g), output** — [`TORCH_GATE_ORDER`]. mib keeps that packing
//! (one matmul per step computes all four gates); the layout is read in exactly one place,
//! [`GateOrder::blocks`], which both this reference ([`Lstm::split_gates`]) and mib's host
//! recurrence (`lstm_packed.rs`) ask for the block of each gate. A wrong order loads without error
//! and is silently wrong, so the golden tests run the LSTM with a deliberately wrong order
//! ([`Lstm::with_gate_order`]) on both implementations and require the comparison to fail.
//!
//! This file is the reference network on burn's ops; [`Kernels::Mib`](crate::Kernels::Mib) runs
//! the same weights through `lstm_packed.rs`, chosen in
//! [`Bundle::lstm_forward`](crate::Bundle::lstm_forward).
//!
//! Tensor paths: PyTorch's `temporal_processing.weight_ih_l{k}` is
//! `temporal_processing.layers.{k}.weight_ih` here (burn's derive names a `Vec` by index); the
//! loader maps the names. The weights are stored transposed (see [`Weights::transposed`]).

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::sigmoid;

use burn::tensor::{Device, Tensor};

use crate::error::{Error, Result};
use crate::nets::weights::Weights;

/// One of the four LSTM gates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Gate {
    /// `i = σ(·)`, how much of the candidate enters the cell.
    Input,
    /// `f = σ(·)`, how much of the cell is kept.
    Forget,
    /// `g = tanh(·)`, the candidate cell value.
    Cell,
    /// `o = σ(·)`, how much of the cell is output.
    Output,
}

/// The storage order of the gate blocks in packed LSTM tensors: entry `k` names the gate held by
/// rows `k*H .. (k+1)*H`. Always a permutation of the four gates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct GateOrder([Gate; 4]);

/// PyTorch's packing: input, forget, cell, output (`W_ii|W_if|W_ig|W_io`).
pub const TORCH_GATE_ORDER: GateOrder =
    GateOrder([Gate::Input, Gate::Forget, Gate::Cell, Gate::Output]);

impl GateOrder {
    /// A storage order; `None` unless `order` names each gate exactly once.
    pub fn new(order: [Gate; 4]) -> Option<Self> {
        let all = [Gate::Input, Gate::Forget, Gate::Cell, Gate::Output];
        all.iter()
            .all(|g| order.iter().filter(|o| *o == g).count() == 1)
            .then_some(Self(order))
    }

    /// The gates in storage order.
    pub fn gates(self) -> [Gate; 4] {
        self.0
    }

    /// The storage block of each gate, in the order input, forget, cell, output: gate `i`'s
    /// pre-activations are columns `blocks()[0]·H .. (blocks()[0] + 1)·H` of a packed `[·, 4H]`
    /// row, and so on. The only place the gate layout is interpreted; both implementations of
    /// the LSTM read the packed gates through it.
    pub fn blocks(self) -> [usize; 4] {
        [Gate::Input, Gate::Forget, Gate::Cell, Gate::Output].map(|gate| {
            // `GateOrder` is a permutation (checked in `GateOrder::new`), so every gate has
            // exactly one block.
            self.0
                .iter()
                .position(|g| *g == gate)
                .expect("GateOrder is a permutation")
        })
    }
}

/// Architecture of the position LSTM. Defaults are the report's (3 layers × 256).
#[derive(Config, Debug, PartialEq)]
pub struct LstmConfig {
    /// Joints of the skeleton, `J`; the sequence has `J*3` steps.
    #[config(default = 22)]
    pub n_joints: usize,
    /// Frames per window, `N`: the LSTM's input size and the output layer's width.
    #[config(default = 50)]
    pub window: usize,
    /// Hidden size `H` of every layer.
    #[config(default = 256)]
    pub hidden: usize,
    /// Stacked LSTM layers.
    #[config(default = 3)]
    pub num_layers: usize,
    /// mib's option: the input holds interpolated translations on generated frames (instead of
    /// zeros) and the output is the difference from them (FORMATS.md "Position LSTM").
    #[config(default = false)]
    pub residual: bool,
}

impl LstmConfig {
    /// Checks that every size is positive.
    pub fn validate(&self) -> Result<()> {
        if self.n_joints == 0 || self.window == 0 || self.hidden == 0 || self.num_layers == 0 {
            return Err(Error::Config {
                what: "lstm",
                message: format!(
                    "n_joints ({}), window ({}), hidden ({}) and num_layers ({}) must be positive",
                    self.n_joints, self.window, self.hidden, self.num_layers
                ),
            });
        }
        Ok(())
    }

    /// The PyTorch state-dict names (without the `lstm.` prefix) and shapes of every tensor.
    pub fn tensor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let h = self.hidden;
        let mut v = Vec::new();
        for k in 0..self.num_layers {
            let d_in = if k == 0 { self.window } else { h };
            v.push((
                format!("temporal_processing.weight_ih_l{k}"),
                vec![4 * h, d_in],
            ));
            v.push((
                format!("temporal_processing.weight_hh_l{k}"),
                vec![4 * h, h],
            ));
            v.push((format!("temporal_processing.bias_ih_l{k}"), vec![4 * h]));
            v.push((format!("temporal_processing.bias_hh_l{k}"), vec![4 * h]));
        }
        v.push(("output_layer.weight".into(), vec![self.window, h]));
        v.push(("output_layer.bias".into(), vec![self.window]));
        v
    }

    /// Builds the model from `{prefix}{name}` tensors (PyTorch names, prefix `lstm.`), gates in
    /// PyTorch's order.
    pub fn load(&self, weights: &mut Weights, prefix: &str) -> Result<PositionLstm> {
        self.validate()?;
        let h = self.hidden;
        let mut layers = Vec::with_capacity(self.num_layers);
        for k in 0..self.num_layers {
            let d_in = if k == 0 { self.window } else { h };
            let p = format!("{prefix}temporal_processing");
            layers.push(LstmLayer {
                weight_ih: weights.transposed(&format!("{p}.weight_ih_l{k}"), [4 * h, d_in])?,
                weight_hh: weights.transposed(&format!("{p}.weight_hh_l{k}"), [4 * h, h])?,
                bias_ih: weights.param(&format!("{p}.bias_ih_l{k}"), [4 * h])?,
                bias_hh: weights.param(&format!("{p}.bias_hh_l{k}"), [4 * h])?,
            });
        }
        Ok(PositionLstm {
            temporal_processing: Lstm {
                layers,
                hidden: h,
                gate_order: TORCH_GATE_ORDER,
            },
            output_layer: weights.linear(&format!("{prefix}output_layer"), h, self.window)?,
            config: self.clone(),
        })
    }
}

/// One LSTM layer's parameters, gates packed as PyTorch packs them (stored transposed).
#[derive(Module, Debug)]
pub struct LstmLayer {
    /// PyTorch `weight_ih_l{k}` `[4H, in]`, stored as `[in, 4H]`.
    pub weight_ih: Param<Tensor<2>>,
    /// PyTorch `weight_hh_l{k}` `[4H, H]`, stored as `[H, 4H]`.
    pub weight_hh: Param<Tensor<2>>,
    /// PyTorch `bias_ih_l{k}`, `[4H]`.
    pub bias_ih: Param<Tensor<1>>,
    /// PyTorch `bias_hh_l{k}`, `[4H]`.
    pub bias_hh: Param<Tensor<1>>,
}

/// A stack of LSTM layers, `batch_first`, zero initial states, no dropout, unidirectional —
/// `torch.nn.LSTM` as the report uses it.
#[derive(Module, Debug)]
pub struct Lstm {
    /// The layers, input first.
    pub layers: Vec<LstmLayer>,
    /// Hidden size `H`.
    pub hidden: usize,
    /// Storage order of the packed gate blocks ([`TORCH_GATE_ORDER`] for every loaded model).
    #[module(skip)]
    pub gate_order: GateOrder,
}

impl Lstm {
    /// The same LSTM reading its packed gates in another order. Only for proving that the golden
    /// tests detect a wrong gate layout; a model loaded from a bundle is always in
    /// [`TORCH_GATE_ORDER`].
    pub fn with_gate_order(mut self, order: GateOrder) -> Self {
        self.gate_order = order;
        self
    }

    /// Splits packed gate pre-activations `[B, 4H]` into `(i, f, g, o)`, each `[B, H]`,
    /// according to [`Lstm::gate_order`] (read through [`GateOrder::blocks`]).
    pub fn split_gates(&self, packed: Tensor<2>) -> [Tensor<2>; 4] {
        // `chunk(4)` of a `4H`-wide tensor gives four blocks, and every block index is < 4.
        let blocks = packed.chunk(4, 1);
        self.gate_order.blocks().map(|k| blocks[k].clone())
    }

    /// Runs all layers over the sequence.
    ///
    /// # Shapes
    /// - input: `[B, L, in]` (batch first, `L` steps)
    /// - output: `[B, L, H]`, the last layer's hidden state at every step
    pub fn forward(&self, input: Tensor<3>) -> Tensor<3> {
        let [b, l, _] = input.dims();
        let h_dim = self.hidden;
        let device: Device = input.device();
        let mut x = input;
        for layer in &self.layers {
            let d_in = x.dims()[2];
            // Input projections of all steps at once: [B*L, in] × [in, 4H] + (b_ih + b_hh).
            let bias = layer
                .bias_ih
                .val()
                .add(layer.bias_hh.val())
                .unsqueeze_dim(0);
            let xw = x
                .reshape([b * l, d_in])
                .matmul(layer.weight_ih.val())
                .add(bias)
                .reshape([b, l, 4 * h_dim]);
            let w_hh = layer.weight_hh.val();
            let mut h = Tensor::<2>::zeros([b, h_dim], &device);
            let mut c = Tensor::<2>::zeros([b, h_dim], &device);
            let mut outputs = Vec::with_capacity(l);
            for step in 0..l {
                let pre = xw
                    .clone()
                    .narrow(1, step, 1)
                    .reshape([b, 4 * h_dim])
                    .add(h.matmul(w_hh.clone()));
                let [i, f, g, o] = self.split_gates(pre);
                c = sigmoid(f).mul(c).add(sigmoid(i).mul(g.tanh()));
                h = sigmoid(o).mul(c.clone().tanh());
                outputs.push(h.clone());
            }
            x = Tensor::stack(outputs, 1);
        }
        x
    }
}

/// The position model: [`Lstm`] over the translation channels, then `output_layer`.
#[derive(Module, Debug)]
pub struct PositionLstm {
    /// PyTorch `temporal_processing`, `nn.LSTM(window, hidden, num_layers, batch_first)`.
    pub temporal_processing: Lstm,
    /// PyTorch `output_layer`, `Linear(hidden, window)`.
    pub output_layer: Linear,
    /// The configuration the model was built from.
    #[module(skip)]
    pub config: LstmConfig,
}

impl PositionLstm {
    /// The configuration.
    pub fn config(&self) -> &LstmConfig {
        &self.config
    }

    /// The same model reading its gates in `order` (see [`Lstm::with_gate_order`]; for both
    /// implementations of a bundle's LSTM,
    /// [`Bundle::with_lstm_gate_order`](crate::Bundle::with_lstm_gate_order)).
    pub fn with_gate_order(mut self, order: GateOrder) -> Self {
        self.temporal_processing = self.temporal_processing.with_gate_order(order);
        self
    }

    /// Predicts translations (or, `residual`, their difference from interpolation), on burn's
    /// ops (the reference; [`Bundle::lstm_forward`](crate::Bundle::lstm_forward) chooses between
    /// this and mib's kernels).
    ///
    /// # Shapes
    /// - input: `[B, J*3, N]`, one channel's trajectory per sequence step; generated frames 0
    ///   (or interpolated, `residual`)
    /// - output: `[B, J*3, N]`
    pub fn forward(&self, input: Tensor<3>) -> Tensor<3> {
        self.output_layer
            .forward(self.temporal_processing.forward(input))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::nets::weights::{HostTensor, synthetic_tensors, to_host};
    use burn::tensor::TensorData;
    use std::collections::HashMap;

    fn sig(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    /// A direct f64 implementation of torch.nn.LSTM (one layer) on host data.
    fn reference(
        x: &[f64],
        [b, l, d]: [usize; 3],
        w_ih: &HostTensor,
        w_hh: &HostTensor,
        b_ih: &HostTensor,
        b_hh: &HostTensor,
        h_dim: usize,
    ) -> Vec<f64> {
        let mut out = vec![0.0; b * l * h_dim];
        for bi in 0..b {
            let mut h = vec![0.0; h_dim];
            let mut c = vec![0.0; h_dim];
            for t in 0..l {
                let mut pre = vec![0.0; 4 * h_dim];
                for (r, p) in pre.iter_mut().enumerate() {
                    let mut s = b_ih.data[r] as f64 + b_hh.data[r] as f64;
                    for k in 0..d {
                        s += w_ih.data[r * d + k] as f64 * x[(bi * l + t) * d + k];
                    }
                    for k in 0..h_dim {
                        s += w_hh.data[r * h_dim + k] as f64 * h[k];
                    }
                    *p = s;
                }
                for u in 0..h_dim {
                    let i = sig(pre[u]);
                    let f = sig(pre[h_dim + u]);
                    let g = pre[2 * h_dim + u].tanh();
                    let o = sig(pre[3 * h_dim + u]);
                    c[u] = f * c[u] + i * g;
                    h[u] = o * c[u].tanh();
                }
                out[(bi * l + t) * h_dim..(bi * l + t + 1) * h_dim].copy_from_slice(&h);
            }
        }
        out
    }

    #[test]
    fn one_layer_matches_the_torch_equations_and_gate_order_matters() {
        let cfg = LstmConfig::new()
            .with_n_joints(2)
            .with_window(5)
            .with_hidden(4)
            .with_num_layers(1);
        let shapes: Vec<_> = cfg
            .tensor_shapes()
            .into_iter()
            .map(|(n, s)| (format!("lstm.{n}"), s))
            .collect();
        let tensors = synthetic_tensors(&shapes, 3, 0.5);
        let get = |n: &str| {
            tensors
                .iter()
                .find(|(k, _)| k == n)
                .map(|(_, t)| t.clone())
                .expect("synthetic tensor exists")
        };
        let (b, l, d) = (2, 6, 5);
        let x: Vec<f64> = (0..b * l * d)
            .map(|i| ((i * 7 % 11) as f64 - 5.0) / 5.0)
            .collect();
        let want = reference(
            &x,
            [b, l, d],
            &get("lstm.temporal_processing.weight_ih_l0"),
            &get("lstm.temporal_processing.weight_hh_l0"),
            &get("lstm.temporal_processing.bias_ih_l0"),
            &get("lstm.temporal_processing.bias_hh_l0"),
            4,
        );
        for backend in Backend::ALL {
            let device = backend.device();
            let mut w = Weights::from_tensors(tensors.clone(), HashMap::new(), &device);
            let model = cfg.load(&mut w, "lstm.").expect("synthetic weights fit");
            w.finish(|_| false).expect("all tensors used");
            let input = Tensor::<3>::from_data(
                TensorData::new(x.iter().map(|v| *v as f32).collect::<Vec<_>>(), [b, l, d]),
                &device,
            );
            let got = to_host(model.temporal_processing.forward(input.clone())).expect("read back");
            let worst = got
                .data
                .iter()
                .zip(&want)
                .map(|(g, w)| (*g as f64 - w).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-5, "{backend}: worst {worst}");

            let wrong = model.with_gate_order(
                GateOrder::new([Gate::Input, Gate::Forget, Gate::Output, Gate::Cell])
                    .expect("a permutation"),
            );
            let got = to_host(wrong.temporal_processing.forward(input)).expect("read back");
            let worst = got
                .data
                .iter()
                .zip(&want)
                .map(|(g, w)| (*g as f64 - w).abs())
                .fold(0.0, f64::max);
            assert!(
                worst > 1e-2,
                "{backend}: a wrong gate order went unnoticed ({worst})"
            );
        }
    }

    #[test]
    fn gate_order_must_be_a_permutation() {
        assert!(GateOrder::new([Gate::Input, Gate::Input, Gate::Cell, Gate::Output]).is_none());
        assert_eq!(
            GateOrder::new([Gate::Input, Gate::Forget, Gate::Cell, Gate::Output]),
            Some(TORCH_GATE_ORDER)
        );
    }

    #[test]
    fn multi_layer_shapes() {
        let cfg = LstmConfig::new()
            .with_n_joints(2)
            .with_window(7)
            .with_hidden(3)
            .with_num_layers(3);
        let device = Backend::Flex.device();
        let shapes: Vec<_> = cfg
            .tensor_shapes()
            .into_iter()
            .map(|(n, s)| (format!("lstm.{n}"), s))
            .collect();
        let mut w =
            Weights::from_tensors(synthetic_tensors(&shapes, 4, 0.5), HashMap::new(), &device);
        let model = cfg.load(&mut w, "lstm.").expect("synthetic weights fit");
        let input = Tensor::<3>::from_data(
            TensorData::new(crate::rng::Rng::new(8).normals_f32(2 * 6 * 7), [2, 6, 7]),
            &device,
        );
        let out = to_host(model.forward(input)).expect("f32");
        assert_eq!(out.shape, vec![2, 6, 7]);
    }

    #[test]
    fn gate_blocks_follow_the_storage_order() {
        assert_eq!(TORCH_GATE_ORDER.blocks(), [0, 1, 2, 3]);
        let order = GateOrder::new([Gate::Output, Gate::Input, Gate::Cell, Gate::Forget])
            .expect("a permutation");
        // Input is stored second, forget fourth, cell third, output first.
        assert_eq!(order.blocks(), [1, 3, 2, 0]);
    }
}
