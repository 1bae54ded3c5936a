//! mib's CPU kernels for the networks' hot path, and [`Kernels`], the choice between them and
//! burn's own ops:
//!
//! - the GEMM convolutions of the UNet's batch path (`Gemm` in `unet_packed.rs`), on plain
//!   `f32` slices in burn's `[B, C, L]` row-major layout: a convolution is one im2col copy and
//!   **one** GEMM (`gemm` 0.19, the same crate burn-flex uses) against the PyTorch weight as it is stored,
//!   `[C_out, C_in·K]`, followed by one pass that adds the bias and applies the layer's
//!   activation and the inference BatchNorm's affine map (and, for a block's first norm, its
//!   time term); a transposed convolution is one GEMM against the weight packed once as
//!   `[C_out·K, C_in]` and a col2im pass. (burn-flex 0.22 runs a 1-D convolution as a 3-D one,
//!   im2col tiles plus a channels-last transpose per call, several times the arithmetic at the
//!   UNet's shapes.) One window takes the panel convolutions of `panel.rs` instead;
//! - the branch-free elementwise functions ([`exp`], [`mish`], [`sigmoid`], [`tanh`]);
//! - [`vectorized`], macerator's run-time SIMD dispatch, and [`matmul`], the GEMM the LSTM's
//!   input projections use.
//!
//! A batch of several windows is split over rayon's current pool (the pool burn-flex uses;
//! `RAYON_NUM_THREADS` sets its size); each part is a single-threaded GEMM.
//!
//! The LSTM's recurrence (`lstm_packed.rs`) and the elementwise passes here run through
//! macerator's run-time SIMD dispatch ([`vectorized`]), so plain loops compile to the CPU's
//! widest vectors.
//!
//! Numerically these kernels differ from burn's and PyTorch's only by summation order and by
//! [`exp`]'s polynomial (≤ 2 ulp); the golden tests hold them to the same tolerances as burn's
//! own ops (`tests/golden.rs`).

use std::sync::Arc;

use macerator::{AutoArch, Simd, WithSimd};
use rayon::prelude::*;

use crate::error::Error;

/// Which implementation runs the networks' layers (UNet and LSTM). Both compute the same
/// networks; they differ by summation order only (within the golden tolerances, `tests/golden.rs`).
/// Chosen per call in [`Bundle::unet_forward`](crate::Bundle::unet_forward),
/// [`Bundle::unet_trace`](crate::Bundle::unet_trace) and
/// [`Bundle::lstm_forward`](crate::Bundle::lstm_forward) (and by
/// [`FillOptions::kernels`](crate::FillOptions::kernels) for a fill).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[non_exhaustive]
pub enum Kernels {
    /// mib's CPU kernels, on weights packed when the bundle loads: for one window, direct
    /// convolutions on output-channel panels (`panel.rs`); for batches, one GEMM per
    /// convolution; the bias, Mish, BatchNorm and time term fused into the pass that stores
    /// the output; the LSTM's recurrence on the host. The default; several times faster than
    /// `Burn` on the CPU backends.
    #[default]
    Mib,
    /// burn's own tensor operations (`Conv1d`, `mish`, …), layer by layer as the module tree
    /// describes them ([`SimpleUnet`](crate::SimpleUnet),
    /// [`PositionLstm`](crate::PositionLstm)): the reference the fused path is tested against.
    Burn,
}

mib_core::named_enum! {
    Kernels, "kernels", Error, |message| Error::Config { what: "kernels", message };
    Mib => "mib",
    Burn => "burn",
}

/// Batched convolutions of at least this many multiply-adds are split across rayon's threads.
const PARALLEL_MACS: usize = 1 << 20;

/// `x·tanh(softplus(x))`, PyTorch's `mish`, with one exponential:
/// `tanh(ln(1+eˣ)) = n/(n+2)` where `n = eˣ(eˣ+2)`. Above 20 the factor is 1 in f32 (PyTorch's
/// softplus switches to the identity there too); below −87 it is 0.
#[inline(always)]
pub fn mish(x: f32) -> f32 {
    let e = exp(x.min(20.0));
    let n = e * (e + 2.0);
    let y = x * n / (n + 2.0);
    // Below −87 the clamped exponential would leave ≈ x·e⁻⁸⁷; the true value is 0 in f32.
    let y = if x < -87.0 { 0.0 } else { y };
    if x > 20.0 { x } else { y }
}

/// `eˣ` for `x ≤ 88`, branch-free so that loops over it vectorise (Cephes' `expf`: range
/// reduction by `ln 2` in two parts, degree-5 polynomial, exponent bits set directly; relative
/// error ≤ 2 ulp). Inputs below −87 return `e⁻⁸⁷`'s neighbourhood, i.e. ≈ 0.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5·2²³: adding and subtracting it rounds to the nearest integer.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4_f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let e_r = p * r * r + r + 1.0;
    // 2ⁿ from the bits of `t` (its low mantissa bits hold n + 0x40_0000, as ROUND's do 0x40_0000),
    // with integer ops only: no float → int conversion, so the loop stays vector-wide.
    let pow2n = f32::from_bits(
        t.to_bits()
            .wrapping_sub(ROUND.to_bits())
            .wrapping_add(127)
            .wrapping_shl(23),
    );
    e_r * pow2n
}

/// `1/(1+e⁻ˣ)`, branch-free (see [`exp`]).
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// `tanh x = 2σ(2x) − 1`, branch-free; absolute error ≤ 1.2e-7.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    2.0 * sigmoid(2.0 * x) - 1.0
}

/// What happens to each output element `acc` (the convolution's sum) of output channel `c` and
/// batch element `b`, in one pass: the one finish of both kernel families (the GEMM convolutions
/// here and the panel convolutions of `panel.rs`).
#[derive(Debug, Clone, Copy)]
pub enum Finish<'a> {
    /// `acc + bias[c]`.
    Bias,
    /// `mish(acc + bias[c])·scale[c] + shift[c] (+ shift_b[b·C + c])` — a UNet block's
    /// `bnorm(mish(conv(x)))`, with the block's time term as `shift_b` after the first norm.
    MishAffine {
        /// Per-channel scale, `[C]`.
        scale: &'a [f32],
        /// Per-channel shift, `[C]`.
        shift: &'a [f32],
        /// Per batch element and channel, `[B, C]`, added after the affine map.
        shift_b: Option<&'a [f32]>,
    },
}

impl Finish<'_> {
    /// The same finish for channels `r` of batch element `b`, of `c` channels per element.
    pub(crate) fn part(self, b: usize, c: usize, r: std::ops::Range<usize>) -> Self {
        match self {
            Finish::Bias => Finish::Bias,
            Finish::MishAffine {
                scale,
                shift,
                shift_b,
            } => Finish::MishAffine {
                scale: &scale[r.clone()],
                shift: &shift[r.clone()],
                shift_b: shift_b.map(|t| &t[b * c..][r]),
            },
        }
    }
}

/// A `Conv1d` (groups 1, dilation 1, symmetric zero padding) with its weight as PyTorch stores
/// it, `[C_out, C_in, K]` = row-major `[C_out, C_in·K]`.
#[derive(Debug, Clone)]
pub struct Conv1dPacked {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding on each side.
    pub padding: usize,
    /// `[C_out, C_in·K]`, shared with whoever else reads the weight in PyTorch's layout.
    pub weight: Arc<[f32]>,
    /// `[C_out]`.
    pub bias: Vec<f32>,
}

impl Conv1dPacked {
    /// Output length for an input of `l_in` frames (`0` if the kernel does not fit).
    pub fn out_len(&self, l_in: usize) -> usize {
        (l_in + 2 * self.padding)
            .checked_sub(self.kernel)
            .map_or(0, |v| v / self.stride + 1)
    }

    /// The convolution of `x` (`[b, C_in, l_in]`) with `epi` applied, as `[b, C_out, l_out]`.
    ///
    /// # Panics
    /// If `x.len() != b·C_in·l_in` or `epi`'s slices are shorter than `C_out` (`b·C_out`).
    pub fn forward(&self, x: &[f32], b: usize, l_in: usize, epi: Finish<'_>) -> Vec<f32> {
        assert_eq!(x.len(), b * self.c_in * l_in, "conv1d input size");
        let l_out = self.out_len(l_in);
        let threads = rayon::current_num_threads();
        let macs = b * l_out * self.c_out * self.c_in * self.kernel;
        if threads > 1 && b > 1 && macs >= PARALLEL_MACS {
            // Batch elements split over the threads, each part a serial convolution.
            let per = b.div_ceil(threads);
            let parts: Vec<Vec<f32>> = x
                .par_chunks(per * self.c_in * l_in)
                .enumerate()
                .map(|(i, xs)| {
                    let bs = xs.len() / (self.c_in * l_in);
                    let mut o = Vec::with_capacity(bs * self.c_out * l_out);
                    self.forward_into(xs, bs, l_in, epi, i * per, &mut o);
                    o
                })
                .collect();
            parts.concat()
        } else {
            let mut out = Vec::with_capacity(b * self.c_out * l_out);
            self.forward_into(x, b, l_in, epi, 0, &mut out);
            out
        }
    }

    /// The convolution of batch elements `b0 .. b0 + b`, appended to `out`, on the calling
    /// thread.
    fn forward_into(
        &self,
        x: &[f32],
        b: usize,
        l_in: usize,
        epi: Finish<'_>,
        b0: usize,
        out: &mut Vec<f32>,
    ) {
        let l_out = self.out_len(l_in);
        let nn = b * l_out;
        let kd = self.c_in * self.kernel;
        with_scratch(|scratch| {
            let Scratch { col, acc } = scratch;
            let rhs = if self.kernel == 1 && self.stride == 1 && self.padding == 0 && b == 1 {
                x
            } else {
                col.resize(kd * nn, 0.0);
                self.im2col(x, b, l_in, l_out, &mut col[..kd * nn]);
                &col[..kd * nn]
            };
            acc.resize(self.c_out * nn, 0.0);
            let acc = &mut acc[..self.c_out * nn];
            matmul(acc, &self.weight, rhs, self.c_out, kd, nn);
            vectorized(FinishRows {
                conv: self,
                acc,
                out,
                b,
                b0,
                l_out,
                epi,
            });
        });
    }

    /// `col[(ci·K + k), (bi·l_out + o)] = x[bi, ci, o·stride + k − pad]`, 0 outside the input.
    fn im2col(&self, x: &[f32], b: usize, l_in: usize, l_out: usize, col: &mut [f32]) {
        let (s, p) = (self.stride, self.padding);
        let nn = b * l_out;
        for k in 0..self.kernel {
            // Outputs o whose input index o·s + k − p lies in [0, l_in).
            let lo = if k >= p { 0 } else { (p - k).div_ceil(s) };
            let hi = if l_in + p > k {
                ((l_in + p - k - 1) / s + 1).min(l_out)
            } else {
                0
            };
            let lo = lo.min(hi);
            for ci in 0..self.c_in {
                let row = &mut col[(ci * self.kernel + k) * nn..][..nn];
                for bi in 0..b {
                    let src = &x[(bi * self.c_in + ci) * l_in..][..l_in];
                    let dst = &mut row[bi * l_out..][..l_out];
                    dst[..lo].fill(0.0);
                    dst[hi..].fill(0.0);
                    let first = lo * s + k - p;
                    if s == 1 {
                        dst[lo..hi].copy_from_slice(&src[first..first + (hi - lo)]);
                    } else {
                        for (d, v) in dst[lo..hi].iter_mut().zip(src[first..].iter().step_by(s)) {
                            *d = *v;
                        }
                    }
                }
            }
        }
    }
}

/// The epilogue of [`Conv1dPacked::forward_into`] over all rows, as one [`vectorized`] op.
struct FinishRows<'a> {
    conv: &'a Conv1dPacked,
    acc: &'a mut [f32],
    out: &'a mut Vec<f32>,
    b: usize,
    b0: usize,
    l_out: usize,
    epi: Finish<'a>,
}

impl WithSimd for FinishRows<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self) {
        let (nn, l_out, c_out) = (self.b * self.l_out, self.l_out, self.conv.c_out);
        // Three passes, so that the one with the exponential runs over the whole contiguous
        // buffer at full vector width instead of over rows of 13–50 values.
        for (row, &bias) in self.acc.chunks_exact_mut(nn).zip(&self.conv.bias) {
            for v in row.iter_mut() {
                *v += bias;
            }
        }
        if let Finish::MishAffine {
            scale,
            shift,
            shift_b,
        } = self.epi
        {
            for v in self.acc.iter_mut() {
                *v = mish(*v);
            }
            for c in 0..c_out {
                for bi in 0..self.b {
                    let sc = scale[c];
                    let sh = shift[c] + shift_b.map_or(0.0, |t| t[(self.b0 + bi) * c_out + c]);
                    for v in self.acc[c * nn + bi * l_out..][..l_out].iter_mut() {
                        *v = *v * sc + sh;
                    }
                }
            }
        }
        // The sums were [C_out, (bi, o)]; the output is [bi, C_out, o]. Appending (rather than
        // writing into a zeroed buffer) spares a memset of every activation.
        for bi in 0..self.b {
            for c in 0..c_out {
                self.out
                    .extend_from_slice(&self.acc[c * nn + bi * l_out..][..l_out]);
            }
        }
    }
}

/// A tensor's elements as f32 on the host, row-major: the kernels' input. Zero-copy on flex
/// when `t` is contiguous and not shared; other dtypes are converted.
pub(crate) fn host_f32<const D: usize>(t: burn::tensor::Tensor<D>) -> Vec<f32> {
    match t.into_data().convert::<f32>().try_into_vec::<f32>() {
        Ok(v) => v,
        Err(e) => unreachable!("converted to f32: {e:?}"),
    }
}

/// Runs `op` compiled for the best instruction set of this CPU (AVX-512, AVX2 + FMA, …:
/// macerator's run-time dispatch, the one burn-flex uses), so that the plain loops inside it
/// vectorise to that width. `op`'s `with_simd` must be `#[inline(always)]`, and so must what it
/// calls in its loops.
#[inline]
pub(crate) fn vectorized<Op: WithSimd>(op: Op) -> Op::Output {
    AutoArch::new().dispatch(op)
}

/// Per-thread buffers reused across calls (im2col columns, GEMM sums), so that the sampler loop
/// does not allocate and fault in fresh pages for them at every layer.
#[derive(Default)]
struct Scratch {
    col: Vec<f32>,
    acc: Vec<f32>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// Runs `f` with this thread's scratch buffers, or fresh ones if they are in use (a rayon
/// thread waiting inside one kernel may run another caller's kernel).
fn with_scratch<R>(f: impl FnOnce(&mut Scratch) -> R) -> R {
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut s) => f(&mut s),
        Err(_) => f(&mut Scratch::default()),
    })
}

/// A `ConvTranspose1d` (groups 1, dilation 1, no output padding), its PyTorch weight
/// `[C_in, C_out, K]` packed once as row-major `[C_out·K, C_in]`.
#[derive(Debug, Clone)]
pub struct ConvTranspose1dPacked {
    /// Input channels.
    pub c_in: usize,
    /// Output channels.
    pub c_out: usize,
    /// Kernel size.
    pub kernel: usize,
    /// Stride.
    pub stride: usize,
    /// Padding removed from each side of the full output.
    pub padding: usize,
    /// `[C_out·K, C_in]`.
    pub weight: Vec<f32>,
    /// `[C_out]`.
    pub bias: Vec<f32>,
}

impl ConvTranspose1dPacked {
    /// Packs PyTorch's `[C_in, C_out, K]` weight.
    ///
    /// # Panics
    /// If `weight.len() != c_in·c_out·kernel` or `bias.len() != c_out`.
    pub fn from_pytorch(
        weight: &[f32],
        bias: Vec<f32>,
        [c_in, c_out, kernel]: [usize; 3],
        stride: usize,
        padding: usize,
    ) -> Self {
        assert_eq!(
            weight.len(),
            c_in * c_out * kernel,
            "conv_transpose1d weight"
        );
        assert_eq!(bias.len(), c_out, "conv_transpose1d bias");
        let mut packed = vec![0f32; weight.len()];
        for ci in 0..c_in {
            for co in 0..c_out {
                for k in 0..kernel {
                    packed[(co * kernel + k) * c_in + ci] = weight[(ci * c_out + co) * kernel + k];
                }
            }
        }
        Self {
            c_in,
            c_out,
            kernel,
            stride,
            padding,
            weight: packed,
            bias,
        }
    }

    /// Output length for an input of `l_in` frames.
    pub fn out_len(&self, l_in: usize) -> usize {
        ((l_in.max(1) - 1) * self.stride + self.kernel).saturating_sub(2 * self.padding)
    }

    /// The transposed convolution of `x` (`[b, C_in, l_in]`) plus bias, as `[b, C_out, l_out]`.
    ///
    /// # Panics
    /// If `x.len() != b·C_in·l_in`.
    pub fn forward(&self, x: &[f32], b: usize, l_in: usize) -> Vec<f32> {
        assert_eq!(x.len(), b * self.c_in * l_in, "conv_transpose1d input size");
        let l_out = self.out_len(l_in);
        let mut out = vec![0f32; b * self.c_out * l_out];
        let threads = rayon::current_num_threads();
        let macs = b * l_in * self.c_out * self.kernel * self.c_in;
        if threads > 1 && b > 1 && macs >= PARALLEL_MACS {
            let per = b.div_ceil(threads);
            out.par_chunks_mut(per * self.c_out * l_out)
                .zip(x.par_chunks(per * self.c_in * l_in))
                .for_each(|(o, xs)| self.forward_into(xs, xs.len() / (self.c_in * l_in), l_in, o));
        } else {
            self.forward_into(x, b, l_in, &mut out);
        }
        out
    }

    fn forward_into(&self, x: &[f32], b: usize, l_in: usize, out: &mut [f32]) {
        let l_out = self.out_len(l_in);
        let nn = b * l_in;
        let rows = self.c_out * self.kernel;
        with_scratch(|scratch| {
            let Scratch {
                col: gathered,
                acc: cols,
            } = scratch;
            // Channels first over the whole batch: xc[ci, (bi·l_in + i)].
            let xc = if b == 1 {
                x
            } else {
                gathered.resize(self.c_in * nn, 0.0);
                for bi in 0..b {
                    for ci in 0..self.c_in {
                        gathered[ci * nn + bi * l_in..][..l_in]
                            .copy_from_slice(&x[(bi * self.c_in + ci) * l_in..][..l_in]);
                    }
                }
                &gathered[..self.c_in * nn]
            };
            cols.resize(rows * nn, 0.0);
            let cols = &mut cols[..rows * nn];
            matmul(cols, &self.weight, xc, rows, self.c_in, nn);
            // col2im: out[bi, co, i·stride + k − pad] += cols[(co·K + k), (bi·l_in + i)].
            for bi in 0..b {
                for co in 0..self.c_out {
                    let dst = &mut out[(bi * self.c_out + co) * l_out..][..l_out];
                    dst.fill(self.bias[co]);
                    for k in 0..self.kernel {
                        let src = &cols[(co * self.kernel + k) * nn + bi * l_in..][..l_in];
                        for (i, &v) in src.iter().enumerate() {
                            let j = (i * self.stride + k) as isize - self.padding as isize;
                            if j >= 0 && (j as usize) < l_out {
                                dst[j as usize] += v;
                            }
                        }
                    }
                }
            }
        });
    }
}

/// `dst[m, n] = lhs[m, k] · rhs[k, n]`, all row-major and contiguous, on the calling thread.
///
/// (Splitting one product over rayon's threads was measured and rejected: at batch 1 the
/// products take 20–300 µs and the waiting workers cost more than the split saves; parallelism
/// comes from splitting batches instead.)
pub(crate) fn matmul(dst: &mut [f32], lhs: &[f32], rhs: &[f32], m: usize, k: usize, n: usize) {
    assert!(dst.len() == m * n && lhs.len() == m * k && rhs.len() == k * n);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        dst.fill(0.0);
        return;
    }
    gemm_serial(dst, lhs, rhs, m, k, n);
}

// The call into `gemm`, whose API takes raw pointers and strides: one of mib's `unsafe` blocks
// (the others are panel.rs's vector load, store and prefetch helpers).
#[allow(unsafe_code)]
fn gemm_serial(dst: &mut [f32], lhs: &[f32], rhs: &[f32], m: usize, k: usize, n: usize) {
    // The bounds the unsafe call relies on, checked in every build (a few comparisons per GEMM).
    assert!(
        dst.len() == m * n && lhs.len() == m * k && rhs.len() == k * n,
        "gemm: {m}×{k} · {k}×{n} into {} elements from {} and {}",
        dst.len(),
        lhs.len(),
        rhs.len()
    );
    // SAFETY: the three slices hold exactly m·n, m·k and k·n elements (asserted above),
    // row-major with the strides given; `dst` is exclusively borrowed and does not alias the
    // inputs. `read_dst = false`, so `dst`'s old contents are never read.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            1,
            k as isize,
            rhs.as_ptr(),
            1,
            n as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Largest absolute difference of two equally long slices (tests).
#[cfg(test)]
pub(crate) fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "compared slices differ in length");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::nets::weights::to_host;
    use crate::rng::Rng;
    use burn::module::Param;
    use burn::nn::PaddingConfig1d;
    use burn::nn::conv::{Conv1d, ConvTranspose1d};
    use burn::tensor::{Tensor, TensorData};

    /// `n` normal values times `scale` (shared with the panel tests).
    pub(crate) fn random(rng: &mut Rng, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| rng.normal() as f32 * scale).collect()
    }

    /// A parameter tensor of `shape` holding `data`, on the flex backend.
    pub(crate) fn param<const D: usize>(data: &[f32], shape: [usize; D]) -> Param<Tensor<D>> {
        let device = Backend::Flex.device();
        Param::from_tensor(Tensor::from_data(
            TensorData::new(data.to_vec(), shape),
            &device,
        ))
    }

    #[test]
    fn exp_and_mish_match_the_standard_library() {
        let mut worst_exp = 0f64;
        let mut worst_mish = 0f64;
        for i in 0..=200_000 {
            let x = -90.0 + 180.0 * i as f32 / 200_000.0;
            if x <= 88.0 {
                let want = (x as f64).exp();
                let rel = ((exp(x) as f64 - want) / want).abs();
                if x >= -87.0 {
                    worst_exp = worst_exp.max(rel);
                }
            }
            let xd = x as f64;
            let sp = if xd > 20.0 { xd } else { xd.exp().ln_1p() };
            let want = xd * sp.tanh();
            let err = (mish(x) as f64 - want).abs() / want.abs().max(1e-6);
            worst_mish = worst_mish.max(err);
        }
        assert!(worst_exp < 3e-7, "exp relative error {worst_exp}");
        assert!(worst_mish < 1e-6, "mish relative error {worst_mish}");
        assert_eq!(mish(0.0), 0.0);
        assert_eq!(mish(1e30), 1e30);
        assert!(mish(-1e30).abs() < 1e-30);
        for i in 0..=20_000 {
            let x = -30.0 + 60.0 * i as f32 / 20_000.0;
            let xd = x as f64;
            assert!(
                (sigmoid(x) as f64 - 1.0 / (1.0 + (-xd).exp())).abs() < 2e-7,
                "σ({x})"
            );
            assert!((tanh(x) as f64 - xd.tanh()).abs() < 3e-7, "tanh({x})");
        }
        assert!(sigmoid(-1e30) < 1e-37);
        assert_eq!(sigmoid(1e30), 1.0);
        assert_eq!(tanh(1e30), 1.0);
        assert_eq!(tanh(-1e30), -1.0);
    }

    #[test]
    fn conv1d_matches_burn_for_strides_batches_and_threads() {
        let device = Backend::Flex.device();
        let mut rng = Rng::new(3);
        // (c_in, c_out, k, stride, pad, l, b): the UNet's shapes in miniature, a 1×1 head, and
        // one large enough for the batch-parallel path (with more than one rayon thread).
        for (c_in, c_out, k, stride, pad, l, b) in [
            (7, 5, 5, 1, 2, 11, 1),
            (7, 5, 5, 2, 2, 11, 3),
            (9, 4, 1, 1, 0, 6, 1),
            (9, 4, 1, 1, 0, 6, 2),
            (64, 128, 5, 1, 2, 50, 2),
        ] {
            let w = random(&mut rng, c_out * c_in * k, 0.3);
            let bias = random(&mut rng, c_out, 0.3);
            let x = random(&mut rng, b * c_in * l, 1.0);
            let conv = Conv1d {
                weight: param(&w, [c_out, c_in, k]),
                bias: Some(param(&bias, [c_out])),
                stride,
                kernel_size: k,
                dilation: 1,
                groups: 1,
                padding: PaddingConfig1d::Explicit(pad, pad),
            };
            let xt = Tensor::<3>::from_data(TensorData::new(x.clone(), [b, c_in, l]), &device);
            let want = to_host(conv.forward(xt)).expect("f32");
            let packed = Conv1dPacked {
                c_in,
                c_out,
                kernel: k,
                stride,
                padding: pad,
                weight: w.into(),
                bias,
            };
            assert_eq!(want.shape, vec![b, c_out, packed.out_len(l)]);
            let got = packed.forward(&x, b, l, Finish::Bias);
            assert!(
                max_abs_diff(&got, &want.data) < 1e-4,
                "conv {c_in}->{c_out} k{k} s{stride}"
            );

            // The fused epilogue equals the unfused arithmetic.
            let scale = random(&mut rng, c_out, 1.0);
            let shift = random(&mut rng, c_out, 1.0);
            let shift_b = random(&mut rng, b * c_out, 1.0);
            let fused = packed.forward(
                &x,
                b,
                l,
                Finish::MishAffine {
                    scale: &scale,
                    shift: &shift,
                    shift_b: Some(&shift_b),
                },
            );
            let lo = packed.out_len(l);
            let mut expected = got.clone();
            for bi in 0..b {
                for c in 0..c_out {
                    for o in 0..lo {
                        let v = &mut expected[(bi * c_out + c) * lo + o];
                        *v = mish(*v) * scale[c] + shift[c] + shift_b[bi * c_out + c];
                    }
                }
            }
            assert!(max_abs_diff(&fused, &expected) < 1e-5);
        }
    }

    #[test]
    fn conv_transpose1d_matches_burn() {
        let device = Backend::Flex.device();
        let mut rng = Rng::new(5);
        for (c_in, c_out, k, stride, pad, l, b) in [
            (6, 4, 4, 2, 1, 7, 1),
            (6, 4, 4, 2, 1, 7, 3),
            (5, 3, 3, 1, 0, 4, 2),
            (96, 96, 4, 2, 1, 25, 1),
            // Large enough for the batch-parallel path (with more than one rayon thread).
            (96, 96, 4, 2, 1, 25, 2),
        ] {
            let w = random(&mut rng, c_in * c_out * k, 0.3);
            let bias = random(&mut rng, c_out, 0.3);
            let x = random(&mut rng, b * c_in * l, 1.0);
            let conv = ConvTranspose1d {
                weight: param(&w, [c_in, c_out, k]),
                bias: Some(param(&bias, [c_out])),
                stride,
                kernel_size: k,
                dilation: 1,
                groups: 1,
                padding: pad,
                padding_out: 0,
                channels: [c_in, c_out],
            };
            let xt = Tensor::<3>::from_data(TensorData::new(x.clone(), [b, c_in, l]), &device);
            let want = to_host(conv.forward(xt)).expect("f32");
            let packed =
                ConvTranspose1dPacked::from_pytorch(&w, bias, [c_in, c_out, k], stride, pad);
            assert_eq!(want.shape, vec![b, c_out, packed.out_len(l)]);
            let got = packed.forward(&x, b, l);
            assert!(
                max_abs_diff(&got, &want.data) < 1e-4,
                "convT {c_in}->{c_out} b{b}"
            );
        }
    }
}
