//! mib's fast path for the rotation UNet ([`Kernels::Mib`](crate::Kernels::Mib)): the weights of a
//! loaded [`SimpleUnet`] packed once, the time conditioning of each diffusion step computed once
//! and cached, and the network's one walk ([`walk`]) on two families of host kernels:
//!
//! - **one window** (what a fill or a transition runs 5–50 times in a row): the panel
//!   convolutions of `panel.rs` ([`Panel`]) — activations channels-last (`[1, L, C]`) from the
//!   first convolution to the head, every convolution a direct product on weights packed into
//!   output-channel panels (each weight streamed once per forward, prefetched, into register
//!   tiles over channels), bias, Mish, BatchNorm and the block's time term applied before the
//!   store, every transposed convolution split into its stride phases;
//! - **several windows** (`mib eval`, `fill_many`, long clips): the GEMM convolutions of
//!   `kernels.rs` ([`Gemm`]) — every convolution one im2col copy and **one** GEMM over the whole
//!   batch against the PyTorch weight as it is stored, every transposed convolution one GEMM and
//!   a col2im pass, channels-first activations. A batch of `B` windows is one product with `B·L`
//!   columns, so the weights are read once per layer whatever the batch.
//!
//! Both fold the 1×1 head and the per-frame Linear into one convolution. The reference on
//! burn's ops is `unet.rs`; the choice between the two is made in
//! [`Bundle::unet_forward`](crate::Bundle::unet_forward) and
//! [`Bundle::unet_trace`](crate::Bundle::unet_trace).

use std::collections::HashMap;
use std::fmt;
use std::sync::{Arc, Mutex};

use burn::nn::conv::{Conv1d, ConvTranspose1d};
use burn::nn::{Linear, PaddingConfig1d};
use burn::tensor::{Device, Tensor, TensorData};

use crate::error::{Error, Result};
use crate::fast::kernels::{Conv1dPacked, ConvTranspose1dPacked, Finish, host_f32};
use crate::fast::panel::{Geometry, PanelConv1d, PanelConvTranspose1d};
use crate::nets::time_embedding::TimeEmbedding;
use crate::nets::unet::{
    BatchNorm1d, Block, SimpleUnet, TimeConditioning, UnetExecutor, UnetTrace, time_term, walk,
};
use crate::nets::weights::{to_host, transpose};

/// A [`SimpleUnet`]'s weights packed for mib's CPU kernels ([`Kernels::Mib`](crate::Kernels::Mib)):
/// the panel network for one window and the GEMM network for batches, each BatchNorm reduced
/// to its per-channel `(scale, shift)`, the per-frame Linear as a 1×1 convolution folded into
/// the head. Built once by [`PackedUnet::pack`] when a bundle loads; the time MLPs stay burn
/// modules, clones of the reference's (they run once per step on `[B, 32]`).
pub(crate) struct PackedUnet {
    /// The reference's `time_mlp`.
    time_mlp: TimeEmbedding,
    /// The reference blocks' `time_mlp`s, down then up.
    block_time_mlps: Vec<Linear>,
    /// One window.
    panel: HostUnet<Panel>,
    /// Several windows.
    batch: HostUnet<Gemm>,
    /// Time terms per diffusion step (by the step's f32 bits): a sampler visits the same steps
    /// in every fill, so each is computed once per model.
    time_cache: Mutex<HashMap<u32, Arc<Vec<Vec<f32>>>>>,
}

/// Most steps whose time terms [`PackedUnet`] keeps (DDPM's 1,000 fit).
const TIME_CACHE_STEPS: usize = 4096;

impl fmt::Debug for PackedUnet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PackedUnet")
            .field("conv0", &[self.panel.conv0.c_in, self.panel.conv0.c_out])
            .field("downs", &self.panel.downs.len())
            .field("ups", &self.panel.ups.len())
            .finish_non_exhaustive()
    }
}

/// A convolution's (or a transposed convolution's) weight on the host as PyTorch stores it
/// (`[C_out, C_in, k]`, transposed: `[C_in, C_out, k]`), with the bias and the geometry: what
/// both kernel families are packed from.
struct ConvWeights {
    weight: Arc<[f32]>,
    bias: Vec<f32>,
    shape: [usize; 3],
    stride: usize,
    padding: usize,
}

fn unsupported(message: &str) -> Error {
    Error::Config {
        what: "unet",
        message: format!("mib's kernels need {message}"),
    }
}

fn host(t: Tensor<1>) -> Result<Vec<f32>> {
    Ok(to_host(t)?.data)
}

fn bias_of(bias: &Option<burn::module::Param<Tensor<1>>>, c_out: usize) -> Result<Vec<f32>> {
    match bias {
        Some(b) => host(b.val()),
        None => Ok(vec![0.0; c_out]),
    }
}

impl ConvWeights {
    /// A `Conv1d` with groups 1, dilation 1 and symmetric zero padding.
    fn conv(conv: &Conv1d) -> Result<Self> {
        let shape = conv.weight.val().dims();
        let padding = match conv.padding {
            PaddingConfig1d::Explicit(a, b) if a == b => a,
            PaddingConfig1d::Valid => 0,
            ref other => {
                return Err(unsupported(&format!(
                    "symmetric explicit padding, got {other:?}"
                )));
            }
        };
        if conv.groups != 1 || conv.dilation != 1 {
            return Err(unsupported("groups 1 and dilation 1"));
        }
        Ok(Self {
            weight: to_host(conv.weight.val())?.data.into(),
            bias: bias_of(&conv.bias, shape[0])?,
            shape,
            stride: conv.stride,
            padding,
        })
    }

    /// A `ConvTranspose1d` with groups 1, dilation 1 and no output padding.
    fn conv_transpose(t: &ConvTranspose1d) -> Result<Self> {
        let shape = t.weight.val().dims();
        if t.groups != 1 || t.dilation != 1 || t.padding_out != 0 {
            return Err(unsupported(
                "transposed convolutions with groups 1, dilation 1 and no output padding",
            ));
        }
        Ok(Self {
            weight: to_host(t.weight.val())?.data.into(),
            bias: bias_of(&t.bias, shape[1])?,
            shape,
            stride: t.stride,
            padding: t.padding,
        })
    }

    /// A per-frame `Linear` as a 1×1 convolution. burn stores its weight as `[in, out]`;
    /// PyTorch's `[out, in]` is its transpose (the layout surgery of `weights.rs`, undone).
    fn linear(linear: &Linear) -> Result<Self> {
        let w = to_host(linear.weight.val())?;
        let (d_in, d_out) = (w.shape[0], w.shape[1]);
        Ok(Self {
            weight: transpose(&w.data, d_in, d_out).into(),
            bias: bias_of(&linear.bias, d_out)?,
            shape: [d_out, d_in, 1],
            stride: 1,
            padding: 0,
        })
    }

    /// The 1×1 convolution `second ∘ first` (both 1×1), in f64: `W = W₂·W₁`, `b = W₂·b₁ + b₂`.
    fn fold_1x1(second: &Self, first: &Self) -> Self {
        let ([cm, ci, _], [co, _, _]) = (first.shape, second.shape);
        let mut weight = vec![0f32; co * ci];
        let mut bias = vec![0f32; co];
        for o in 0..co {
            for i in 0..ci {
                weight[o * ci + i] = (0..cm)
                    .map(|m| second.weight[o * cm + m] as f64 * first.weight[m * ci + i] as f64)
                    .sum::<f64>() as f32;
            }
            bias[o] = ((0..cm)
                .map(|m| second.weight[o * cm + m] as f64 * first.bias[m] as f64)
                .sum::<f64>()
                + second.bias[o] as f64) as f32;
        }
        Self {
            weight: weight.into(),
            bias,
            shape: [co, ci, 1],
            stride: 1,
            padding: 0,
        }
    }
}

/// One activation on the host, `[b, l, c]` for [`Panel`], `[b, c, l]` for [`Gemm`].
#[derive(Debug, Clone)]
struct Act {
    data: Vec<f32>,
    b: usize,
    c: usize,
    l: usize,
}

/// `[b, rows, cols]` → `[b, cols, rows]`: channels-first ↔ channels-last.
fn transpose_frames(x: &[f32], b: usize, rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0f32; x.len()];
    for (src, dst) in x
        .chunks_exact(rows * cols)
        .zip(out.chunks_exact_mut(rows * cols))
        .take(b)
    {
        for r in 0..rows {
            for c in 0..cols {
                dst[c * rows + r] = src[r * cols + c];
            }
        }
    }
    out
}

/// A family of host convolutions and the activation layout it works in.
trait HostKernels {
    /// A packed `Conv1d`.
    type Conv;
    /// A packed `ConvTranspose1d`.
    type ConvTranspose;
    /// Activations are `[b, l, c]` (else `[b, c, l]`).
    const CHANNELS_LAST: bool;
    /// Packs a convolution for register tile `g` (if the family has one).
    fn pack_conv(w: &ConvWeights, g: Geometry) -> Self::Conv;
    /// Packs a transposed convolution.
    fn pack_conv_transpose(w: &ConvWeights, g: Geometry) -> Self::ConvTranspose;
    /// The convolution of `x` with `finish` applied.
    fn conv(conv: &Self::Conv, x: &Act, finish: Finish<'_>) -> Act;
    /// The transposed convolution of `x` plus bias.
    fn conv_transpose(conv: &Self::ConvTranspose, x: &Act) -> Act;
}

/// The panel convolutions of `panel.rs`, channels-last: one window.
struct Panel;

impl HostKernels for Panel {
    type Conv = PanelConv1d;
    type ConvTranspose = PanelConvTranspose1d;
    const CHANNELS_LAST: bool = true;

    fn pack_conv(w: &ConvWeights, g: Geometry) -> PanelConv1d {
        PanelConv1d::from_pytorch(&w.weight, &w.bias, w.shape, w.stride, w.padding, g)
    }

    fn pack_conv_transpose(w: &ConvWeights, g: Geometry) -> PanelConvTranspose1d {
        PanelConvTranspose1d::from_pytorch(&w.weight, &w.bias, w.shape, w.stride, w.padding, g)
    }

    fn conv(conv: &PanelConv1d, x: &Act, finish: Finish<'_>) -> Act {
        Act {
            data: conv.forward(&x.data, x.b, x.l, finish),
            b: x.b,
            c: conv.c_out,
            l: conv.out_len(x.l),
        }
    }

    fn conv_transpose(conv: &PanelConvTranspose1d, x: &Act) -> Act {
        Act {
            data: conv.forward(&x.data, x.b, x.l),
            b: x.b,
            c: conv.c_out,
            l: conv.out_len(x.l),
        }
    }
}

/// The GEMM convolutions of `kernels.rs`, channels-first: batches. A convolution reads the
/// PyTorch weight it was packed from (shared, not copied).
struct Gemm;

impl HostKernels for Gemm {
    type Conv = Conv1dPacked;
    type ConvTranspose = ConvTranspose1dPacked;
    const CHANNELS_LAST: bool = false;

    fn pack_conv(w: &ConvWeights, _: Geometry) -> Conv1dPacked {
        let [c_out, c_in, kernel] = w.shape;
        Conv1dPacked {
            c_in,
            c_out,
            kernel,
            stride: w.stride,
            padding: w.padding,
            weight: w.weight.clone(),
            bias: w.bias.clone(),
        }
    }

    fn pack_conv_transpose(w: &ConvWeights, _: Geometry) -> ConvTranspose1dPacked {
        ConvTranspose1dPacked::from_pytorch(&w.weight, w.bias.clone(), w.shape, w.stride, w.padding)
    }

    fn conv(conv: &Conv1dPacked, x: &Act, finish: Finish<'_>) -> Act {
        Act {
            data: conv.forward(&x.data, x.b, x.l, finish),
            b: x.b,
            c: conv.c_out,
            l: conv.out_len(x.l),
        }
    }

    fn conv_transpose(conv: &ConvTranspose1dPacked, x: &Act) -> Act {
        Act {
            data: conv.forward(&x.data, x.b, x.l),
            b: x.b,
            c: conv.c_out,
            l: conv.out_len(x.l),
        }
    }
}

/// One UNet level packed for kernel family `K`.
struct HostBlock<K: HostKernels> {
    conv1: K::Conv,
    conv2: K::Conv,
    bn1: (Vec<f32>, Vec<f32>),
    bn2: (Vec<f32>, Vec<f32>),
    transform: Option<K::ConvTranspose>,
}

impl<K: HostKernels> HostBlock<K> {
    /// `transform(bnorm2(mish(conv2(bnorm1(mish(conv1(x))) + time))))`, `time` as `[b, C_out]`.
    fn forward(&self, x: &Act, time: &[f32]) -> Act {
        let h = K::conv(
            &self.conv1,
            x,
            Finish::MishAffine {
                scale: &self.bn1.0,
                shift: &self.bn1.1,
                shift_b: Some(time),
            },
        );
        let h = K::conv(
            &self.conv2,
            &h,
            Finish::MishAffine {
                scale: &self.bn2.0,
                shift: &self.bn2.1,
                shift_b: None,
            },
        );
        match &self.transform {
            Some(t) => K::conv_transpose(t, &h),
            None => h,
        }
    }
}

/// A block's weights on the host, what both families are packed from.
struct BlockWeights {
    conv1: ConvWeights,
    conv2: ConvWeights,
    bn1: (Vec<f32>, Vec<f32>),
    bn2: (Vec<f32>, Vec<f32>),
    transform: Option<ConvWeights>,
}

impl BlockWeights {
    fn of(block: &Block) -> Result<Self> {
        let affine = |bn: &BatchNorm1d| -> Result<(Vec<f32>, Vec<f32>)> {
            let (scale, shift) = bn.affine();
            Ok((host(scale)?, host(shift)?))
        };
        Ok(Self {
            conv1: ConvWeights::conv(&block.conv1)?,
            conv2: ConvWeights::conv(&block.conv2)?,
            bn1: affine(&block.bnorm1)?,
            bn2: affine(&block.bnorm2)?,
            transform: block
                .transform
                .as_ref()
                .map(ConvWeights::conv_transpose)
                .transpose()?,
        })
    }

    fn pack<K: HostKernels>(&self, g: Geometry) -> HostBlock<K> {
        HostBlock {
            conv1: K::pack_conv(&self.conv1, g),
            conv2: K::pack_conv(&self.conv2, g),
            bn1: self.bn1.clone(),
            bn2: self.bn2.clone(),
            transform: self
                .transform
                .as_ref()
                .map(|t| K::pack_conv_transpose(t, g)),
        }
    }
}

/// A whole UNet's weights on the host (the convolutions in PyTorch's layout), read once from
/// the burn modules and packed into both families.
struct UnetWeights {
    conv0: ConvWeights,
    downs: Vec<BlockWeights>,
    ups: Vec<BlockWeights>,
    output: ConvWeights,
    output_linear: ConvWeights,
    head: ConvWeights,
}

impl UnetWeights {
    fn of(unet: &SimpleUnet) -> Result<Self> {
        let output = ConvWeights::conv(&unet.output)?;
        if output.shape[2] != 1 || output.stride != 1 || output.padding != 0 {
            return Err(unsupported("a 1×1 output convolution"));
        }
        let output_linear = ConvWeights::linear(&unet.output_linear)?;
        let head = ConvWeights::fold_1x1(&output_linear, &output);
        let blocks = |b: &[Block]| b.iter().map(BlockWeights::of).collect::<Result<_>>();
        Ok(Self {
            conv0: ConvWeights::conv(&unet.conv0)?,
            downs: blocks(&unet.downs)?,
            ups: blocks(&unet.ups)?,
            output,
            output_linear,
            head,
        })
    }
}

/// A UNet packed for kernel family `K`.
struct HostUnet<K: HostKernels> {
    conv0: K::Conv,
    downs: Vec<HostBlock<K>>,
    ups: Vec<HostBlock<K>>,
    output: K::Conv,
    output_linear: K::Conv,
    /// `output_linear ∘ output` folded into one 1×1 convolution (both are linear per frame),
    /// computed in f64 at load.
    head: K::Conv,
}

impl<K: HostKernels> HostUnet<K> {
    fn pack(w: &UnetWeights, g: Geometry) -> Self {
        Self {
            conv0: K::pack_conv(&w.conv0, g),
            downs: w.downs.iter().map(|b| b.pack(g)).collect(),
            ups: w.ups.iter().map(|b| b.pack(g)).collect(),
            output: K::pack_conv(&w.output, g),
            output_linear: K::pack_conv(&w.output_linear, g),
            head: K::pack_conv(&w.head, g),
        }
    }

    /// The forward pass of `x` (`[b, C_in, N]`, the reference's layout) with the time terms
    /// `time` (one `[b, C]` vector per down then up block), recording into `trace`.
    fn forward(&self, x: Tensor<3>, time: &[Vec<f32>], trace: Option<&mut UnetTrace>) -> Tensor<3> {
        let device = x.device();
        let [b, c, l] = x.dims();
        let data = host_f32(x);
        let data = if K::CHANNELS_LAST {
            transpose_frames(&data, b, c, l)
        } else {
            data
        };
        let run = HostRun { net: self, device };
        let (downs, ups) = time.split_at(self.downs.len());
        walk(&run, &Act { data, b, c, l }, downs, ups, trace)
    }
}

/// A [`HostUnet`] running one forward pass on the host; its results become tensors on
/// `device`.
struct HostRun<'a, K: HostKernels> {
    net: &'a HostUnet<K>,
    device: Device,
}

impl<K: HostKernels> UnetExecutor for HostRun<'_, K> {
    type Act = Act;
    type Block = HostBlock<K>;
    type Time = Vec<f32>;

    fn conv0(&self, x: &Act) -> Act {
        K::conv(&self.net.conv0, x, Finish::Bias)
    }

    fn downs(&self) -> &[HostBlock<K>] {
        &self.net.downs
    }

    fn ups(&self) -> &[HostBlock<K>] {
        &self.net.ups
    }

    fn block(&self, block: &HostBlock<K>, x: &Act, time: &Vec<f32>) -> Act {
        block.forward(x, time)
    }

    fn join(&self, h: &Act, skip: &Act) -> Act {
        let (b, n) = (h.b, h.l.min(skip.l));
        let mut joined = Vec::with_capacity(b * (h.c + skip.c) * n);
        for bi in 0..b {
            if K::CHANNELS_LAST {
                // The concatenation along channels joins each frame's two rows.
                for f in 0..n {
                    joined.extend_from_slice(&h.data[(bi * h.l + f) * h.c..][..h.c]);
                    joined.extend_from_slice(&skip.data[(bi * skip.l + f) * skip.c..][..skip.c]);
                }
            } else {
                for a in [h, skip] {
                    for ci in 0..a.c {
                        joined.extend_from_slice(&a.data[(bi * a.c + ci) * a.l..][..n]);
                    }
                }
            }
        }
        Act {
            data: joined,
            b,
            c: h.c + skip.c,
            l: n,
        }
    }

    fn output(&self, h: &Act) -> Act {
        K::conv(&self.net.output, h, Finish::Bias)
    }

    fn output_linear(&self, h: &Act) -> Act {
        K::conv(&self.net.output_linear, h, Finish::Bias)
    }

    fn head(&self, h: &Act) -> Act {
        K::conv(&self.net.head, h, Finish::Bias)
    }

    fn record(&self, a: &Act) -> Tensor<3> {
        let data = if K::CHANNELS_LAST {
            transpose_frames(&a.data, a.b, a.l, a.c)
        } else {
            a.data.clone()
        };
        Tensor::from_data(TensorData::new(data, [a.b, a.c, a.l]), &self.device)
    }
}

impl PackedUnet {
    /// Packs the weights of `unet` for this CPU's register tile.
    pub(crate) fn pack(unet: &SimpleUnet) -> Result<Self> {
        Self::pack_for(unet, Geometry::detect())
    }

    /// Packs the weights of `unet` for register tile `g`.
    fn pack_for(unet: &SimpleUnet, g: Geometry) -> Result<Self> {
        let weights = UnetWeights::of(unet)?;
        Ok(Self {
            time_mlp: unet.time_mlp.clone(),
            block_time_mlps: unet
                .downs
                .iter()
                .chain(&unet.ups)
                .map(|b| b.time_mlp.clone())
                .collect(),
            panel: HostUnet::pack(&weights, g),
            batch: HostUnet::pack(&weights, g),
            time_cache: Mutex::new(HashMap::new()),
        })
    }

    /// The step-dependent tensors for steps `t`, as [`SimpleUnet::condition`] computes them
    /// (the same modules and ops).
    fn condition(&self, t: &[f32]) -> TimeConditioning {
        let emb = self
            .time_mlp
            .forward(t, &self.time_mlp.linear.weight.val().device());
        let mut terms: Vec<Tensor<3>> = self
            .block_time_mlps
            .iter()
            .map(|l| time_term(l, emb.clone()))
            .collect();
        let ups = terms.split_off(self.panel.downs.len());
        TimeConditioning {
            downs: terms,
            ups,
            emb,
        }
    }

    /// [`SimpleUnet::forward`] on mib's kernels, the time terms of each step taken from (or
    /// computed once into) the per-step cache.
    ///
    /// # Shapes
    /// As [`SimpleUnet::forward`].
    pub(crate) fn forward(&self, x: Tensor<3>, t: &[f32]) -> Tensor<3> {
        self.run(x, &self.cached_time_terms(t), None)
    }

    /// [`SimpleUnet::forward_trace`] on mib's kernels: the 1×1 head unfolded, to record the
    /// convolution's output, and the time terms computed afresh (not cached).
    ///
    /// # Shapes
    /// As [`SimpleUnet::forward`].
    pub(crate) fn trace(&self, x: Tensor<3>, t: &[f32]) -> UnetTrace {
        let cond = self.condition(t);
        let mut trace = UnetTrace::empty(cond.emb.clone(), &x);
        let time = Self::time_terms(&cond, x.dims()[0]);
        trace.output = self.run(x, &time, Some(&mut trace));
        trace
    }

    /// The time terms of `cond` on the host, one `[b, C]` vector per down then up block (a
    /// batch-1 conditioning is broadcast to `b`).
    fn time_terms(cond: &TimeConditioning, b: usize) -> Vec<Vec<f32>> {
        cond.downs
            .iter()
            .chain(&cond.ups)
            .map(|t| {
                let [tb, tc, _] = t.dims();
                let v = host_f32(t.clone());
                if tb == b { v } else { v.repeat(b) }
                    .into_iter()
                    .take(b * tc)
                    .collect()
            })
            .collect()
    }

    /// The time terms for steps `t` from the per-step cache, computing (with the burn time
    /// MLPs) and keeping those of steps not seen before.
    fn cached_time_terms(&self, t: &[f32]) -> Vec<Vec<f32>> {
        let per_step: Vec<Arc<Vec<Vec<f32>>>> = t
            .iter()
            .map(|&ti| {
                let key = ti.to_bits();
                let hit = self
                    .time_cache
                    .lock()
                    .ok()
                    .and_then(|c| c.get(&key).cloned());
                hit.unwrap_or_else(|| {
                    let terms = Arc::new(Self::time_terms(&self.condition(&[ti]), 1));
                    if let Ok(mut c) = self.time_cache.lock()
                        && c.len() < TIME_CACHE_STEPS
                    {
                        c.insert(key, terms.clone());
                    }
                    terms
                })
            })
            .collect();
        (0..self.block_time_mlps.len())
            .map(|i| per_step.iter().flat_map(|s| s[i].iter().copied()).collect())
            .collect()
    }

    /// The forward pass of the reference's [`walk`] on mib's kernels; `time` from
    /// [`PackedUnet::time_terms`]. One window: the panel convolutions (each weight streamed once
    /// per forward, into register tiles over channels); several: one GEMM per layer over the
    /// whole batch, faster there (BENCHMARKS.md, issue 16).
    fn run(&self, x: Tensor<3>, time: &[Vec<f32>], trace: Option<&mut UnetTrace>) -> Tensor<3> {
        if x.dims()[0] > 1 {
            self.batch.forward(x, time, trace)
        } else if rayon::current_num_threads() > 1 && rayon::current_thread_index().is_none() {
            // On one of the pool's threads, so that the large convolutions hand half their
            // channels to the other one cheaply (`PanelConv1d::forward`).
            rayon::scope(|_| self.panel.forward(x, time, trace))
        } else {
            self.panel.forward(x, time, trace)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::nets::unet::UnetVariant;
    use crate::nets::unet::tests::{small, weights_for};

    #[test]
    fn the_trace_records_the_unfolded_head_of_the_folded_forward() {
        for backend in Backend::ALL {
            let device = backend.device();
            let cfg = small(UnetVariant::Cond, true);
            let mut w = weights_for(&cfg, &device);
            let net = cfg.load(&mut w, "unet.").expect("synthetic weights fit");
            let packed = PackedUnet::pack(&net).expect("packs");
            let x = Tensor::<3>::ones([2, cfg.in_channels(), 50], &device);
            let tr = packed.trace(x.clone(), &[3.0, 700.0]);
            assert_eq!(tr.time_emb.dims(), [2, 8]);
            assert_eq!(tr.downs.len(), 2);
            assert_eq!(tr.ups.len(), 2);
            assert_eq!(tr.output_conv.dims(), [2, 18, 50]);
            // The trace records the 1×1 head unfolded; the forward pass folds it.
            let out = packed.forward(x, &[3.0, 700.0]);
            let diff = out.sub(tr.output).abs().max().into_scalar::<f32>();
            assert!(diff < 1e-5, "{diff}");
        }
    }

    #[test]
    fn mib_kernels_equal_burn_ops_with_and_without_the_step_cache() {
        for backend in Backend::ALL {
            let device = backend.device();
            for (variant, residual) in [(UnetVariant::Angles, true), (UnetVariant::Cond, false)] {
                let cfg = small(variant, residual);
                let mut w = weights_for(&cfg, &device);
                let net = cfg.load(&mut w, "unet.").expect("synthetic weights fit");
                let x = Tensor::<3>::from_data(
                    TensorData::new(
                        crate::rng::Rng::new(4).normals_f32(3 * cfg.in_channels() * 50),
                        [3, cfg.in_channels(), 50],
                    ),
                    &device,
                );
                let t = [3.0, 700.0, 3.0];
                // One window (the panel path) as well as three (the GEMM path).
                let x1 = x.clone().slice([0..1]);
                let burn1 = to_host(net.forward(x1.clone(), &t[..1])).expect("f32");
                let time1 = PackedUnet::time_terms(&net.condition(&t[..1]), 1);
                for g in [Geometry::detect(), Geometry { mr: 32 }] {
                    let packed = PackedUnet::pack_for(&net, g).expect("packs");
                    let one = to_host(packed.run(x1.clone(), &time1, None)).expect("f32");
                    let d = crate::fast::kernels::max_abs_diff(&burn1.data, &one.data);
                    assert!(d < 1e-4, "{backend} {variant:?} {g:?}: one window {d}");
                }
                let burn = to_host(net.forward(x.clone(), &t)).expect("f32");
                let time = PackedUnet::time_terms(&net.condition(&t), 3);
                // Both register tiles, whichever this CPU uses.
                for g in [Geometry::detect(), Geometry { mr: 32 }] {
                    let packed = PackedUnet::pack_for(&net, g).expect("packs");
                    let fused = to_host(packed.run(x.clone(), &time, None)).expect("f32");
                    // Twice through the step cache: the second call reads the cached terms.
                    for _ in 0..2 {
                        let cached = to_host(packed.forward(x.clone(), &t)).expect("f32");
                        let d = crate::fast::kernels::max_abs_diff(&cached.data, &fused.data);
                        assert!(d < 1e-5, "{backend}: cached vs uncached {d}");
                    }
                    let d = crate::fast::kernels::max_abs_diff(&burn.data, &fused.data);
                    assert!(d < 1e-4, "{backend} {variant:?}: mib vs burn kernels {d}");
                    assert!(
                        burn.data.iter().any(|v| v.abs() > 1e-2),
                        "a non-trivial output"
                    );
                }
            }
        }
    }
}
