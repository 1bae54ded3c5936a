//! mib's fast path for the position LSTM ([`Kernels::Mib`](crate::Kernels::Mib)): the weights
//! of a loaded [`PositionLstm`] copied to the host once, and its forward pass as one GEMM for the
//! input projections of all steps of a layer, then the recurrence (a register-blocked
//! vector–matrix product and one fused gate pass per step) at the CPU's SIMD width. The packed
//! gates are read through [`GateOrder::blocks`](crate::lstm::GateOrder::blocks), like the
//! reference in `lstm.rs`; the choice between the two is made in
//! [`Bundle::lstm_forward`](crate::Bundle::lstm_forward).

use burn::tensor::{Tensor, TensorData};
use macerator::{Simd, WithSimd};

use crate::error::Result;
use crate::fast::kernels::{self, matmul};
use crate::nets::lstm::PositionLstm;
use crate::nets::weights::to_host;

/// A [`PositionLstm`]'s weights on the host, in the layouts of burn's modules (`[in, 4H]`,
/// `[H, 4H]`, `[H, out]`, gates still packed in the model's
/// [`GateOrder`](crate::lstm::GateOrder)).
#[derive(Debug)]
pub(crate) struct PackedLstm {
    layers: Vec<PackedLayer>,
    hidden: usize,
    /// Offsets of the i, f, g, o blocks in a packed row, from
    /// [`GateOrder::blocks`](crate::lstm::GateOrder::blocks).
    gates: [usize; 4],
    /// `[H, out]`.
    out_weight: Vec<f32>,
    out_bias: Vec<f32>,
}

/// One layer's recurrence over the sequence, given every step's input projection `pre`
/// (`[B, L, 4H]`, bias included): `out[b, t] = h_t` (`[B, L, H]`). One [`kernels::vectorized`]
/// op, so the matrix-vector product and the gate pass run at the CPU's SIMD width.
struct Recurrence<'a> {
    /// `[H, 4H]`.
    w_hh: &'a [f32],
    pre: &'a [f32],
    out: &'a mut [f32],
    b: usize,
    l: usize,
    h_dim: usize,
    /// Offsets of the i, f, g, o blocks in a packed row.
    gates: [usize; 4],
}

impl WithSimd for Recurrence<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self) {
        let (h_dim, g4) = (self.h_dim, 4 * self.h_dim);
        let [oi, of, og, oo] = self.gates;
        let mut h = vec![0f32; h_dim];
        let mut c = vec![0f32; h_dim];
        let mut rec = vec![0f32; g4];
        for bi in 0..self.b {
            h.fill(0.0);
            c.fill(0.0);
            for step in 0..self.l {
                let row = (bi * self.l + step) * g4;
                rec.copy_from_slice(&self.pre[row..row + g4]);
                if step > 0 {
                    add_vec_mat(&mut rec, &h, self.w_hh);
                }
                for j in 0..h_dim {
                    let i = kernels::sigmoid(rec[oi + j]);
                    let f = kernels::sigmoid(rec[of + j]);
                    let g = kernels::tanh(rec[og + j]);
                    let o = kernels::sigmoid(rec[oo + j]);
                    c[j] = f * c[j] + i * g;
                    h[j] = o * kernels::tanh(c[j]);
                }
                self.out[(bi * self.l + step) * h_dim..][..h_dim].copy_from_slice(&h);
            }
        }
    }
}

/// `acc += v · W` for `W` `[v.len(), acc.len()]` row-major, 64 outputs at a time kept in
/// registers while the rows stream by.
#[inline(always)]
fn add_vec_mat(acc: &mut [f32], v: &[f32], w: &[f32]) {
    const BLOCK: usize = 64;
    let n = acc.len();
    let full = n / BLOCK * BLOCK;
    for j0 in (0..full).step_by(BLOCK) {
        let mut a = [0f32; BLOCK];
        a.copy_from_slice(&acc[j0..j0 + BLOCK]);
        for (k, &vk) in v.iter().enumerate() {
            let row = &w[k * n + j0..k * n + j0 + BLOCK];
            for (x, &wk) in a.iter_mut().zip(row) {
                *x += vk * wk;
            }
        }
        acc[j0..j0 + BLOCK].copy_from_slice(&a);
    }
    for j in full..n {
        acc[j] += v
            .iter()
            .enumerate()
            .map(|(k, &vk)| vk * w[k * n + j])
            .sum::<f32>();
    }
}

#[derive(Debug)]
struct PackedLayer {
    d_in: usize,
    /// `[in, 4H]`.
    w_ih: Vec<f32>,
    /// `[H, 4H]`.
    w_hh: Vec<f32>,
    /// `b_ih + b_hh`, `[4H]`.
    bias: Vec<f32>,
}

impl PackedLstm {
    /// Copies the weights of `model` to the host, with the gate order it reads them in.
    pub(crate) fn pack(model: &PositionLstm) -> Result<Self> {
        let lstm = &model.temporal_processing;
        let layers = lstm
            .layers
            .iter()
            .map(|l| {
                let w_ih = to_host(l.weight_ih.val())?;
                let b_ih = to_host(l.bias_ih.val())?.data;
                let b_hh = to_host(l.bias_hh.val())?.data;
                Ok(PackedLayer {
                    d_in: w_ih.shape[0],
                    w_ih: w_ih.data,
                    w_hh: to_host(l.weight_hh.val())?.data,
                    bias: b_ih.iter().zip(&b_hh).map(|(a, b)| a + b).collect(),
                })
            })
            .collect::<Result<_>>()?;
        let out_bias = match &model.output_layer.bias {
            Some(b) => to_host(b.val())?.data,
            None => vec![0.0; model.config.window],
        };
        Ok(Self {
            layers,
            hidden: lstm.hidden,
            gates: lstm.gate_order.blocks().map(|k| k * lstm.hidden),
            out_weight: to_host(model.output_layer.weight.val())?.data,
            out_bias,
        })
    }

    /// [`PositionLstm::forward`] on mib's kernels: per layer one GEMM for the input projections
    /// of every step, then the recurrence on the host ([`Recurrence`]); then the output layer as
    /// one GEMM.
    ///
    /// # Shapes
    /// As [`PositionLstm::forward`].
    pub(crate) fn forward(&self, input: Tensor<3>) -> Tensor<3> {
        let device = input.device();
        let [b, l, _] = input.dims();
        let h_dim = self.hidden;
        let g4 = 4 * h_dim;
        let mut x = kernels::host_f32(input);
        let mut pre = vec![0f32; b * l * g4];
        for layer in &self.layers {
            // Input projections of every step: [B·L, in] × [in, 4H] + bias.
            matmul(&mut pre, &x, &layer.w_ih, b * l, layer.d_in, g4);
            for row in pre.chunks_exact_mut(g4) {
                for (v, bias) in row.iter_mut().zip(&layer.bias) {
                    *v += bias;
                }
            }
            let mut out = vec![0f32; b * l * h_dim];
            kernels::vectorized(Recurrence {
                w_hh: &layer.w_hh,
                pre: &pre,
                out: &mut out,
                b,
                l,
                h_dim,
                gates: self.gates,
            });
            x = out;
        }
        let n_out = self.out_bias.len();
        let mut y = vec![0f32; b * l * n_out];
        matmul(&mut y, &x, &self.out_weight, b * l, h_dim, n_out);
        for row in y.chunks_exact_mut(n_out) {
            for (v, bias) in row.iter_mut().zip(&self.out_bias) {
                *v += bias;
            }
        }
        Tensor::from_data(TensorData::new(y, [b, l, n_out]), &device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::nets::lstm::{Gate, GateOrder, LstmConfig};
    use crate::nets::weights::{Weights, synthetic_tensors};
    use std::collections::HashMap;

    fn model(backend: Backend) -> PositionLstm {
        let cfg = LstmConfig::new()
            .with_n_joints(2)
            .with_window(7)
            .with_hidden(3)
            .with_num_layers(3);
        let shapes: Vec<_> = cfg
            .tensor_shapes()
            .into_iter()
            .map(|(n, s)| (format!("lstm.{n}"), s))
            .collect();
        let mut w = Weights::from_tensors(
            synthetic_tensors(&shapes, 4, 0.5),
            HashMap::new(),
            &backend.device(),
        );
        cfg.load(&mut w, "lstm.").expect("synthetic weights fit")
    }

    #[test]
    fn the_host_recurrence_equals_burns_ops_in_every_gate_order() {
        for backend in Backend::ALL {
            let model = model(backend);
            let input = Tensor::<3>::from_data(
                TensorData::new(crate::rng::Rng::new(8).normals_f32(2 * 6 * 7), [2, 6, 7]),
                &backend.device(),
            );
            let want = to_host(model.forward(input.clone())).expect("f32");
            // mib's host recurrence equals burn's ops (multi-layer, batch 2).
            let packed = PackedLstm::pack(&model).expect("packs");
            let got = to_host(packed.forward(input.clone())).expect("f32");
            let d = kernels::max_abs_diff(&got.data, &want.data);
            assert!(d < 1e-5, "{backend}: mib vs burn kernels {d}");

            // A wrong order is read the same wrong way by both, and differs from the right one.
            let order = GateOrder::new([Gate::Input, Gate::Forget, Gate::Output, Gate::Cell])
                .expect("a permutation");
            let wrong = model.with_gate_order(order);
            let burn_wrong = to_host(wrong.forward(input.clone())).expect("f32");
            let packed = PackedLstm::pack(&wrong).expect("packs");
            let mib_wrong = to_host(packed.forward(input)).expect("f32");
            let d = kernels::max_abs_diff(&mib_wrong.data, &burn_wrong.data);
            assert!(d < 1e-5, "{backend}: wrong order, mib vs burn kernels {d}");
            let d = kernels::max_abs_diff(&mib_wrong.data, &want.data);
            assert!(d > 1e-3, "{backend}: the gate order is ignored ({d})");
        }
    }
}
