//! mib's CPU kernels for the networks' hot path: [`Kernels`], the choice between them and burn's
//! own ops; the branch-free elementwise functions ([`exp`], [`mish`], [`sigmoid`], [`tanh`])
//! the fused passes use; [`vectorized`], macerator's run-time SIMD dispatch; and [`matmul`], the
//! GEMM the LSTM's input projections use.
//!
//! The packed networks built on these are `unet_packed.rs` (on the panel convolutions of
//! `panel.rs`) and `lstm_packed.rs`. Their loops run through [`vectorized`], so plain Rust on
//! slices and fixed-size arrays compiles to the CPU's widest vectors.
//!
//! Numerically these kernels differ from burn's and PyTorch's only by summation order and by
//! [`exp`]'s polynomial (≤ 2 ulp); the golden tests hold them to the same tolerances as burn's
//! own ops (`tests/golden.rs`).

use std::fmt;
use std::str::FromStr;

use macerator::{AutoArch, WithSimd};

/// Which implementation runs the networks' layers (UNet and LSTM). Both compute the same
/// networks; they differ by summation order only (within the golden tolerances, `tests/golden.rs`).
/// Chosen per call in [`Bundle::unet_forward`](crate::Bundle::unet_forward),
/// [`Bundle::unet_trace`](crate::Bundle::unet_trace) and
/// [`Bundle::lstm_forward`](crate::Bundle::lstm_forward) (and by
/// [`FillOptions::kernels`](crate::FillOptions::kernels) for a fill).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[non_exhaustive]
pub enum Kernels {
    /// mib's CPU kernels: each convolution is one GEMM with the bias, Mish, BatchNorm and time
    /// term fused into one pass over its output, on weights packed when the bundle loads; the
    /// LSTM's recurrence on the host. The default; several times faster than `Burn` on the CPU
    /// backends.
    #[default]
    Mib,
    /// burn's own tensor operations (`Conv1d`, `mish`, …), layer by layer as the module tree
    /// describes them ([`SimpleUnet`](crate::SimpleUnet),
    /// [`PositionLstm`](crate::PositionLstm)): the reference the fused path is tested against.
    Burn,
}

impl Kernels {
    /// Every implementation, in a stable order.
    pub const ALL: [Kernels; 2] = [Kernels::Mib, Kernels::Burn];

    /// The lowercase name used on command lines (`mib`, `burn`).
    pub fn name(self) -> &'static str {
        match self {
            Kernels::Mib => "mib",
            Kernels::Burn => "burn",
        }
    }
}

impl fmt::Display for Kernels {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Kernels {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "mib" => Ok(Kernels::Mib),
            "burn" => Ok(Kernels::Burn),
            other => Err(format!(
                "unknown kernels {other:?} (expected \"mib\" or \"burn\")"
            )),
        }
    }
}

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

// The one `unsafe` block of mib: the call into `gemm`, whose API takes raw pointers and strides.
#[allow(unsafe_code)]
fn gemm_serial(dst: &mut [f32], lhs: &[f32], rhs: &[f32], m: usize, k: usize, n: usize) {
    debug_assert!(dst.len() == m * n && lhs.len() == m * k && rhs.len() == k * n);
    // SAFETY: the three slices hold exactly m·n, m·k and k·n elements (asserted by the caller),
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
mod tests {
    use super::*;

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
}
