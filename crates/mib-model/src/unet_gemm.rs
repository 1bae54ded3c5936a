//! The UNet's fast path for batches of several windows ([`Kernels::Mib`](crate::Kernels::Mib)):
//! every convolution one im2col copy and **one** GEMM over the whole batch (`kernels.rs`,
//! [`Conv1dPacked`]) against the PyTorch weight as it is stored, with bias, Mish, BatchNorm and
//! the block's time term fused into one pass over its output; every transposed convolution one
//! GEMM and a col2im pass; channels-first activations, as the reference's. A batch of `B`
//! windows is one product with `B·L` columns, so the weights are read once per layer whatever
//! the batch. One window takes the panel convolutions of `panel.rs` instead
//! ([`PackedUnet`](crate::unet_packed::PackedUnet) chooses).

use burn::nn::PaddingConfig1d;
use burn::nn::conv::Conv1d;
use burn::tensor::{Device, Tensor, TensorData};

use crate::error::{Error, Result};
use crate::kernels::{Conv1dPacked, ConvTranspose1dPacked, Epilogue, host_f32};
use crate::unet::{BatchNorm1d, Block, SimpleUnet, UnetTrace};
use crate::weights::{to_host, transpose};

/// A [`SimpleUnet`]'s convolutions packed for the batch path: convolution weights as
/// `[C_out, C_in·K]` (PyTorch's own layout), transposed convolutions as `[C_out·K, C_in]`, each
/// BatchNorm reduced to its per-channel `(scale, shift)`, the per-frame Linear as a 1×1
/// convolution.
pub(crate) struct GemmUnet {
    conv0: Conv1dPacked,
    downs: Vec<PackedBlock>,
    ups: Vec<PackedBlock>,
    output: Conv1dPacked,
    output_linear: Conv1dPacked,
    /// `output_linear ∘ output` folded into one 1×1 convolution.
    head: Conv1dPacked,
}

struct PackedBlock {
    conv1: Conv1dPacked,
    conv2: Conv1dPacked,
    bn1: (Vec<f32>, Vec<f32>),
    bn2: (Vec<f32>, Vec<f32>),
    transform: Option<ConvTranspose1dPacked>,
}

/// One activation on the host: data `[b, c, l]`.
struct Act {
    data: Vec<f32>,
    b: usize,
    c: usize,
    l: usize,
}

impl Act {
    fn tensor(&self, device: &Device) -> Tensor<3> {
        Tensor::from_data(
            TensorData::new(self.data.clone(), [self.b, self.c, self.l]),
            device,
        )
    }
}

fn host(t: Tensor<1>) -> Result<Vec<f32>> {
    Ok(to_host(t)?.data)
}

fn pack_conv(conv: &Conv1d) -> Result<Conv1dPacked> {
    let [c_out, c_in, kernel] = conv.weight.val().dims();
    let padding = match conv.padding {
        PaddingConfig1d::Explicit(a, b) if a == b => a,
        PaddingConfig1d::Valid => 0,
        ref other => {
            return Err(Error::Config {
                what: "unet",
                message: format!("mib's kernels need symmetric explicit padding, got {other:?}"),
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
    Ok(Conv1dPacked {
        c_in,
        c_out,
        kernel,
        stride: conv.stride,
        padding,
        weight: to_host(conv.weight.val())?.data,
        bias,
    })
}

impl PackedBlock {
    fn pack(block: &Block) -> Result<Self> {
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
                Some(ConvTranspose1dPacked::from_pytorch(
                    &to_host(t.weight.val())?.data,
                    bias,
                    [c_in, c_out, kernel],
                    t.stride,
                    t.padding,
                ))
            }
            None => None,
        };
        Ok(Self {
            conv1: pack_conv(&block.conv1)?,
            conv2: pack_conv(&block.conv2)?,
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
            Epilogue::MishAffine {
                scale: &self.bn1.0,
                shift: &self.bn1.1,
                shift_b: Some(time),
            },
        );
        let h = self.conv2.forward(
            &h,
            x.b,
            l1,
            Epilogue::MishAffine {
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

impl GemmUnet {
    /// Packs the convolutions of `unet`.
    pub(crate) fn pack(unet: &SimpleUnet) -> Result<Self> {
        // output_linear is stored as burn's `[in, out]`; the kernel wants PyTorch's `[out, in]`
        // (the layout surgery of `weights.rs`, undone).
        let lw = to_host(unet.output_linear.weight.val())?;
        let (d_in, d_out) = (lw.shape[0], lw.shape[1]);
        let weight = transpose(&lw.data, d_in, d_out);
        let bias = match &unet.output_linear.bias {
            Some(b) => host(b.val())?,
            None => vec![0.0; d_out],
        };
        let output = pack_conv(&unet.output)?;
        let output_linear = Conv1dPacked {
            c_in: d_in,
            c_out: d_out,
            kernel: 1,
            stride: 1,
            padding: 0,
            weight,
            bias,
        };
        let head = fold_1x1(&output_linear, &output);
        Ok(Self {
            conv0: pack_conv(&unet.conv0)?,
            downs: unet
                .downs
                .iter()
                .map(PackedBlock::pack)
                .collect::<Result<_>>()?,
            ups: unet
                .ups
                .iter()
                .map(PackedBlock::pack)
                .collect::<Result<_>>()?,
            output,
            output_linear,
            head,
        })
    }

    /// The forward pass of the reference's `SimpleUnet::run`; `time` as
    /// [`PackedUnet`](crate::unet_packed::PackedUnet) gives it, one `[b, C]` vector per down
    /// then up block.
    pub(crate) fn run(
        &self,
        x: Tensor<3>,
        time: &[Vec<f32>],
        mut trace: Option<&mut UnetTrace>,
    ) -> Tensor<3> {
        let device = x.device();
        let [b, _, l] = x.dims();
        let input = &host_f32(x);
        let (time_downs, time_ups) = time.split_at(self.downs.len());
        let mut h = Act {
            data: self.conv0.forward(input, b, l, Epilogue::Bias),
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
            let mut joined = Vec::with_capacity(b * (h.c + skip.c) * n);
            for bi in 0..b {
                for (a, ch) in [(&h, h.c), (skip, skip.c)] {
                    for ci in 0..ch {
                        joined.extend_from_slice(&a.data[(bi * ch + ci) * a.l..][..n]);
                    }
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
                let out = self.output.forward(&h.data, b, h.l, Epilogue::Bias);
                tr.output_conv = Tensor::from_data(
                    TensorData::new(out.clone(), [b, self.output.c_out, h.l]),
                    &device,
                );
                self.output_linear.forward(&out, b, h.l, Epilogue::Bias)
            }
            None => self.head.forward(&h.data, b, h.l, Epilogue::Bias),
        };
        Tensor::from_data(
            TensorData::new(y, [b, self.output_linear.c_out, h.l]),
            &device,
        )
    }
}

/// The 1×1 convolution `second ∘ first`, in f64.
fn fold_1x1(second: &Conv1dPacked, first: &Conv1dPacked) -> Conv1dPacked {
    let (ci, cm, co) = (first.c_in, first.c_out, second.c_out);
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
    Conv1dPacked {
        c_in: ci,
        c_out: co,
        kernel: 1,
        stride: 1,
        padding: 0,
        weight,
        bias,
    }
}
