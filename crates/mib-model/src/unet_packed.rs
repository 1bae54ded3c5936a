//! mib's fast path for the rotation UNet ([`Kernels::Mib`](crate::Kernels::Mib)): the weights of a
//! loaded [`SimpleUnet`] packed once, the time conditioning of each diffusion step computed once
//! and cached, and two forward passes on them:
//!
//! - **one window** (what a fill or a transition runs 5–50 times in a row): the panel
//!   convolutions of `panel.rs` — activations channels-last (`[1, L, C]`) from the first
//!   convolution to the head, every convolution a direct product on weights packed into
//!   output-channel panels (each weight streamed once per forward, prefetched, into register
//!   tiles over channels), bias, Mish, BatchNorm and the block's time term applied before the
//!   store, every transposed convolution split into its stride phases;
//! - **several windows** (`mib eval`, `fill_many`, long clips): `unet_gemm.rs`, one GEMM per
//!   layer over the whole batch.
//!
//! Both fold the 1×1 head and the per-frame Linear into one convolution. The reference on
//! burn's ops is `unet.rs`; the choice between the two is made in
//! [`Bundle::unet_forward`](crate::Bundle::unet_forward) and
//! [`Bundle::unet_trace`](crate::Bundle::unet_trace).

use std::collections::HashMap;
use std::fmt;
use std::sync::{Arc, Mutex};

use burn::nn::conv::Conv1d;
use burn::nn::{Linear, PaddingConfig1d};
use burn::tensor::{Device, Tensor, TensorData};

use crate::error::{Error, Result};
use crate::kernels::host_f32;
use crate::panel::{Finish, Geometry, PanelConv1d, PanelConvTranspose1d};
use crate::time_embedding::TimeEmbedding;
use crate::unet::{BatchNorm1d, Block, SimpleUnet, TimeConditioning, UnetTrace, time_term};
use crate::unet_gemm::GemmUnet;
use crate::weights::to_host;

/// A [`SimpleUnet`]'s weights packed for mib's CPU kernels ([`Kernels::Mib`](crate::Kernels::Mib)):
/// every convolution and transposed convolution as output-channel panels for this CPU's
/// register tile ([`Geometry`]), each BatchNorm reduced to its per-channel `(scale, shift)`, the
/// per-frame Linear as a 1×1 convolution. Built once by [`PackedUnet::pack`] when a bundle
/// loads; the time MLPs stay burn modules, clones of the reference's (they run once per step on
/// `[B, 32]`).
pub(crate) struct PackedUnet {
    /// The reference's `time_mlp`.
    time_mlp: TimeEmbedding,
    conv0: PanelConv1d,
    downs: Vec<PackedBlock>,
    ups: Vec<PackedBlock>,
    output: PanelConv1d,
    output_linear: PanelConv1d,
    /// `output_linear ∘ output` folded into one 1×1 convolution (both are linear per frame):
    /// `W = W_lin·W_out`, `b = W_lin·b_out + b_lin`, computed in f64 at load.
    head: PanelConv1d,
    /// The same convolutions for batches of several windows (GEMMs over the whole batch).
    batch: GemmUnet,
    /// Time terms per diffusion step (by the step's f32 bits): a sampler visits the same steps
    /// in every fill, so each is computed once per model.
    time_cache: Mutex<HashMap<u32, Arc<Vec<Vec<f32>>>>>,
}

/// Most steps whose time terms [`PackedUnet`] keeps (DDPM's 1,000 fit).
const TIME_CACHE_STEPS: usize = 4096;

impl fmt::Debug for PackedUnet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PackedUnet")
            .field("conv0", &[self.conv0.c_in, self.conv0.c_out])
            .field("downs", &self.downs.len())
            .field("ups", &self.ups.len())
            .finish_non_exhaustive()
    }
}

struct PackedBlock {
    /// The reference block's `time_mlp`.
    time_mlp: Linear,
    conv1: PanelConv1d,
    conv2: PanelConv1d,
    bn1: (Vec<f32>, Vec<f32>),
    bn2: (Vec<f32>, Vec<f32>),
    transform: Option<PanelConvTranspose1d>,
}

/// One activation on the host, channels-last: data `[b, l, c]`.
struct Act {
    data: Vec<f32>,
    b: usize,
    c: usize,
    l: usize,
}

impl Act {
    /// As a burn tensor in the reference's `[b, c, l]` layout (the trace).
    fn tensor(&self, device: &Device) -> Tensor<3> {
        Tensor::from_data(
            TensorData::new(
                transpose_frames(&self.data, self.b, self.l, self.c),
                [self.b, self.c, self.l],
            ),
            device,
        )
    }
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

fn host(t: Tensor<1>) -> Result<Vec<f32>> {
    Ok(to_host(t)?.data)
}

/// A convolution's weights as PyTorch stores them, before packing.
struct ConvWeights {
    /// `[C_out, C_in, k]`.
    weight: Vec<f32>,
    bias: Vec<f32>,
    shape: [usize; 3],
    stride: usize,
    padding: usize,
}

impl ConvWeights {
    fn of(conv: &Conv1d) -> Result<Self> {
        let [c_out, c_in, kernel] = conv.weight.val().dims();
        let padding = match conv.padding {
            PaddingConfig1d::Explicit(a, b) if a == b => a,
            PaddingConfig1d::Valid => 0,
            ref other => {
                return Err(Error::Config {
                    what: "unet",
                    message: format!(
                        "mib's kernels need symmetric explicit padding, got {other:?}"
                    ),
                });
            }
        };
        if conv.groups != 1 || conv.dilation != 1 {
            return Err(Error::Config {
                what: "unet",
                message: "mib's kernels need groups 1 and dilation 1".into(),
            });
        }
        let bias = match &conv.bias {
            Some(b) => host(b.val())?,
            None => vec![0.0; c_out],
        };
        Ok(Self {
            weight: to_host(conv.weight.val())?.data,
            bias,
            shape: [c_out, c_in, kernel],
            stride: conv.stride,
            padding,
        })
    }

    fn pack(&self, g: Geometry) -> PanelConv1d {
        PanelConv1d::from_pytorch(
            &self.weight,
            &self.bias,
            self.shape,
            self.stride,
            self.padding,
            g,
        )
    }
}

fn pack_conv(conv: &Conv1d, g: Geometry) -> Result<PanelConv1d> {
    Ok(ConvWeights::of(conv)?.pack(g))
}

impl PackedBlock {
    fn pack(block: &Block, g: Geometry) -> Result<Self> {
        let affine = |bn: &BatchNorm1d| -> Result<(Vec<f32>, Vec<f32>)> {
            let (scale, shift) = bn.affine();
            Ok((host(scale)?, host(shift)?))
        };
        let transform = match &block.transform {
            Some(t) => {
                let [c_in, c_out, kernel] = t.weight.val().dims();
                let bias = match &t.bias {
                    Some(b) => host(b.val())?,
                    None => vec![0.0; c_out],
                };
                if t.groups != 1 || t.dilation != 1 || t.padding_out != 0 {
                    return Err(Error::Config {
                        what: "unet",
                        message: "mib's kernels need transposed convolutions with groups 1, \
                                  dilation 1 and no output padding"
                            .into(),
                    });
                }
                Some(PanelConvTranspose1d::from_pytorch(
                    &to_host(t.weight.val())?.data,
                    &bias,
                    [c_in, c_out, kernel],
                    t.stride,
                    t.padding,
                    g,
                ))
            }
            None => None,
        };
        Ok(Self {
            time_mlp: block.time_mlp.clone(),
            conv1: pack_conv(&block.conv1, g)?,
            conv2: pack_conv(&block.conv2, g)?,
            bn1: affine(&block.bnorm1)?,
            bn2: affine(&block.bnorm2)?,
            transform,
        })
    }

    /// `transform(bnorm2(mish(conv2(bnorm1(mish(conv1(x))) + time))))`, `time` as `[b, C_out]`.
    fn forward(&self, x: &Act, time: &[f32]) -> Act {
        let l1 = self.conv1.out_len(x.l);
        let h = self.conv1.forward(
            &x.data,
            x.b,
            x.l,
            Finish::MishAffine {
                scale: &self.bn1.0,
                shift: &self.bn1.1,
                shift_b: Some(time),
            },
        );
        let h = self.conv2.forward(
            &h,
            x.b,
            l1,
            Finish::MishAffine {
                scale: &self.bn2.0,
                shift: &self.bn2.1,
                shift_b: None,
            },
        );
        let c = self.conv2.c_out;
        match &self.transform {
            Some(t) => Act {
                data: t.forward(&h, x.b, l1),
                b: x.b,
                c: t.c_out,
                l: t.out_len(l1),
            },
            None => Act {
                data: h,
                b: x.b,
                c,
                l: l1,
            },
        }
    }
}

impl PackedUnet {
    /// Packs the weights of `unet` for this CPU's register tile.
    pub(crate) fn pack(unet: &SimpleUnet) -> Result<Self> {
        Self::pack_for(unet, Geometry::detect())
    }

    /// Packs the weights of `unet` for register tile `g`.
    fn pack_for(unet: &SimpleUnet, g: Geometry) -> Result<Self> {
        // output_linear is stored as burn's `[in, out]`; PyTorch's `[out, in]` is its transpose
        // (the layout surgery of `weights.rs`, undone).
        let lw = to_host(unet.output_linear.weight.val())?;
        let (d_in, d_out) = (lw.shape[0], lw.shape[1]);
        let linear = ConvWeights {
            weight: crate::weights::transpose(&lw.data, d_in, d_out),
            bias: match &unet.output_linear.bias {
                Some(b) => host(b.val())?,
                None => vec![0.0; d_out],
            },
            shape: [d_out, d_in, 1],
            stride: 1,
            padding: 0,
        };
        let output = ConvWeights::of(&unet.output)?;
        if output.shape[2] != 1 || output.stride != 1 || output.padding != 0 {
            return Err(Error::Config {
                what: "unet",
                message: "mib's kernels need a 1×1 output convolution".into(),
            });
        }
        let head = fold_1x1(&linear, &output);
        Ok(Self {
            time_mlp: unet.time_mlp.clone(),
            conv0: pack_conv(&unet.conv0, g)?,
            downs: unet
                .downs
                .iter()
                .map(|b| PackedBlock::pack(b, g))
                .collect::<Result<_>>()?,
            ups: unet
                .ups
                .iter()
                .map(|b| PackedBlock::pack(b, g))
                .collect::<Result<_>>()?,
            output: output.pack(g),
            output_linear: linear.pack(g),
            head: head.pack(g),
            batch: GemmUnet::pack(unet)?,
            time_cache: Mutex::new(HashMap::new()),
        })
    }

    /// The step-dependent tensors for steps `t`, as [`SimpleUnet::condition`] computes them
    /// (the same modules and ops).
    fn condition(&self, t: &[f32]) -> TimeConditioning {
        let emb = self
            .time_mlp
            .forward(t, &self.time_mlp.linear.weight.val().device());
        let terms = |blocks: &[PackedBlock]| -> Vec<Tensor<3>> {
            blocks
                .iter()
                .map(|b| time_term(&b.time_mlp, emb.clone()))
                .collect()
        };
        TimeConditioning {
            downs: terms(&self.downs),
            ups: terms(&self.ups),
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
        let blocks = self.downs.len() + self.ups.len();
        (0..blocks)
            .map(|i| per_step.iter().flat_map(|s| s[i].iter().copied()).collect())
            .collect()
    }

    /// The forward pass of the reference's `SimpleUnet::run` on mib's kernels; `time` from
    /// [`PackedUnet::time_terms`]. One window: the panel convolutions (each weight streamed once
    /// per forward, into register tiles over channels); several: one GEMM per layer over the
    /// whole batch ([`GemmUnet`]), faster there (BENCHMARKS.md, issue 16).
    fn run(&self, x: Tensor<3>, time: &[Vec<f32>], trace: Option<&mut UnetTrace>) -> Tensor<3> {
        if x.dims()[0] > 1 {
            self.batch.run(x, time, trace)
        } else if rayon::current_num_threads() > 1 && rayon::current_thread_index().is_none() {
            // On one of the pool's threads, so that the large convolutions hand half their
            // channels to the other one cheaply (`PanelConv1d::forward_split`).
            rayon::scope(|_| self.run_panel(x, time, trace))
        } else {
            self.run_panel(x, time, trace)
        }
    }

    /// [`PackedUnet::run`] on the panel convolutions, channels-last.
    fn run_panel(
        &self,
        x: Tensor<3>,
        time: &[Vec<f32>],
        mut trace: Option<&mut UnetTrace>,
    ) -> Tensor<3> {
        let device = x.device();
        let [b, c_in, l] = x.dims();
        let input = transpose_frames(&host_f32(x), b, c_in, l);
        let (time_downs, time_ups) = time.split_at(self.downs.len());
        let mut h = Act {
            data: self.conv0.forward(&input, b, l, Finish::Bias),
            b,
            c: self.conv0.c_out,
            l: self.conv0.out_len(l),
        };
        if let Some(tr) = trace.as_deref_mut() {
            tr.conv0 = h.tensor(&device);
        }
        let mut skips = Vec::with_capacity(self.downs.len());
        for (block, t) in self.downs.iter().zip(time_downs) {
            h = block.forward(&h, t);
            if let Some(tr) = trace.as_deref_mut() {
                tr.downs.push(h.tensor(&device));
            }
            skips.push(Act {
                data: h.data.clone(),
                ..h
            });
        }
        for (block, t) in self.ups.iter().zip(time_ups) {
            // As in `SimpleUnet::run`: the first up block's skip is the current activation.
            let skip = skips.pop();
            let skip = skip.as_ref().unwrap_or(&h);
            let n = h.l.min(skip.l);
            // Channels-last, the concatenation along channels joins each frame's two rows.
            let mut joined = Vec::with_capacity(b * (h.c + skip.c) * n);
            for bi in 0..b {
                for f in 0..n {
                    joined.extend_from_slice(&h.data[(bi * h.l + f) * h.c..][..h.c]);
                    joined.extend_from_slice(&skip.data[(bi * skip.l + f) * skip.c..][..skip.c]);
                }
            }
            let joined = Act {
                data: joined,
                b,
                c: h.c + skip.c,
                l: n,
            };
            h = block.forward(&joined, t);
            if let Some(tr) = trace.as_deref_mut() {
                tr.ups.push(h.tensor(&device));
            }
        }
        let y = match trace {
            Some(tr) => {
                // Unfolded, to record the 1×1 convolution's output.
                let out = Act {
                    data: self.output.forward(&h.data, b, h.l, Finish::Bias),
                    b,
                    c: self.output.c_out,
                    l: h.l,
                };
                tr.output_conv = out.tensor(&device);
                self.output_linear.forward(&out.data, b, h.l, Finish::Bias)
            }
            None => self.head.forward(&h.data, b, h.l, Finish::Bias),
        };
        let c_out = self.output_linear.c_out;
        Tensor::from_data(
            TensorData::new(transpose_frames(&y, b, h.l, c_out), [b, c_out, h.l]),
            &device,
        )
    }
}

/// The 1×1 convolution `second ∘ first`, in f64.
fn fold_1x1(second: &ConvWeights, first: &ConvWeights) -> ConvWeights {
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
    ConvWeights {
        weight,
        bias,
        shape: [co, ci, 1],
        stride: 1,
        padding: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::unet::UnetVariant;
    use crate::unet::tests::{small, weights_for};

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
                    let d = crate::kernels::max_abs_diff(&burn1.data, &one.data);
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
                        let d = crate::kernels::max_abs_diff(&cached.data, &fused.data);
                        assert!(d < 1e-5, "{backend}: cached vs uncached {d}");
                    }
                    let d = crate::kernels::max_abs_diff(&burn.data, &fused.data);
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
