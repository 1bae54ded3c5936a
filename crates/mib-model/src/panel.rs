//! Channels-last direct convolutions for the UNet's fast path ([`Kernels::Mib`](crate::Kernels::Mib)),
//! on weights packed once into output-channel panels.
//!
//! At batch 1 the UNet's products are small and thin: 96–384 output channels, K = C_in·k =
//! 480–3,840, but only N = 13–50 frames. A general GEMM tiles the frames with 16–64-wide register
//! tiles that are partly empty, and re-packs its left operand on every call. Here the layout is
//! turned around:
//!
//! - Activations are **channels-last**, `[B, L, C]`. The im2col row of output frame `n` of a
//!   convolution (stride `s`, kernel `k`, input zero-padded) is then the contiguous slice
//!   `x[n·s·C_in ..][.. k·C_in]` of the padded input: no im2col copy at all.
//! - Weights are packed once at load into panels of [`Geometry::mr`] output channels,
//!   `[k·C_in][MR]`, so that one register tile (MR channels × up to [`Geometry::nr`] frames)
//!   streams its panel contiguously and broadcasts one input value per frame and step.
//! - The vectors run over **output channels** (multiples of 16 in the UNet), not frames, so no
//!   lane is wasted on a 13-frame row. Frames are split into tiles of near-equal width.
//! - Bias, Mish, the inference BatchNorm's affine map and the block's time term are applied to
//!   the tile in registers before the one store.
//! - A transposed convolution is split into its `stride` phases: the outputs `o ≡ r − pad
//!   (mod stride)` are a plain stride-1 convolution of the input with the taps `r, r + stride,
//!   …` — again contiguous rows, no col2im, no zeroed output.
//!
//! The tile loops are plain Rust on fixed-size arrays (`[[f32; MR]; W]`), compiled inside
//! macerator's run-time dispatch ([`kernels::vectorized`]) so that LLVM maps them to the
//! widest vectors and FMAs of the CPU (AVX-512: MR = 32 in two registers, 12 frames; AVX2 + FMA:
//! MR = 16, 6 frames; NEON and others: MR = 16, 6 frames). There is no `unsafe` here. On a CPU
//! without FMA, `f32::mul_add` is a library call: correct, slow.
//!
//! Numerically a panel convolution differs from burn's and PyTorch's by summation order only
//! (each output is one fused multiply-add chain over `k·C_in`); the golden tests hold it to the
//! same tolerances (`tests/golden.rs`).

use macerator::{Scalar, Simd, Vector, WithSimd, vload_unaligned, vstore_unaligned};
use rayon::prelude::*;

use crate::kernels::{self, mish};

/// Batched convolutions of at least this many multiply-adds are split across rayon's threads.
const PARALLEL_MACS: usize = 1 << 20;

/// The register tile of this CPU: `mr` output channels (two vectors) by up to `nr` frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Geometry {
    /// Output channels per panel.
    pub mr: usize,
    /// Most frames per tile.
    pub nr: usize,
}

impl Geometry {
    /// This CPU's tile, from macerator's run-time dispatch: two vectors of channels (AVX-512:
    /// 32, AVX2 and NEON: 16 / 8) by 12 frames with 32 vector registers (AVX-512), 6 with 16.
    pub(crate) fn detect() -> Self {
        struct Lanes;
        impl WithSimd for Lanes {
            type Output = usize;
            #[inline(always)]
            fn with_simd<S: Simd>(self) -> usize {
                <f32 as Scalar>::lanes::<S>()
            }
        }
        let lanes = kernels::vectorized(Lanes);
        Self {
            mr: 2 * lanes,
            nr: if lanes >= 16 { 12 } else { 6 },
        }
    }
}

/// A weight matrix `[M, K]` packed as panels of `mr` rows: panel `p` holds rows
/// `p·mr .. p·mr + mr` as `[K][mr]`, zero rows past `M`.
#[derive(Debug, Clone)]
struct Panels {
    mr: usize,
    k: usize,
    m: usize,
    data: Vec<f32>,
}

impl Panels {
    /// Packs the matrix whose element `(m, k)` is `at(m, k)`.
    fn pack(m: usize, k: usize, mr: usize, at: impl Fn(usize, usize) -> f32) -> Self {
        let count = m.div_ceil(mr);
        let mut data = vec![0f32; count * k * mr];
        for p in 0..count {
            let panel = &mut data[p * k * mr..][..k * mr];
            for row in 0..mr.min(m - p * mr) {
                for kk in 0..k {
                    panel[kk * mr + row] = at(p * mr + row, kk);
                }
            }
        }
        Self { mr, k, m, data }
    }

    fn count(&self) -> usize {
        self.m.div_ceil(self.mr)
    }

    fn panel(&self, p: usize) -> &[f32] {
        &self.data[p * self.k * self.mr..][..self.k * self.mr]
    }
}

/// A per-channel vector padded with zeros to whole panels.
fn padded(v: &[f32], m: usize, mr: usize) -> Vec<f32> {
    let mut out = vec![0f32; m.div_ceil(mr) * mr];
    out[..v.len().min(m)].copy_from_slice(&v[..v.len().min(m)]);
    out
}

/// What happens to a convolution's sums before they are stored.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Finish<'a> {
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

/// A `Conv1d` (groups 1, dilation 1, symmetric zero padding) packed into panels, on
/// channels-last activations.
#[derive(Debug, Clone)]
pub(crate) struct PanelConv1d {
    pub c_in: usize,
    pub c_out: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
    geometry: Geometry,
    /// `[C_out, k·C_in]` with `k` index `tap·C_in + c_in` (the channels-last im2col row).
    panels: Panels,
    /// `[C_out]`, padded to whole panels.
    bias: Vec<f32>,
}

impl PanelConv1d {
    /// Packs PyTorch's `[C_out, C_in, k]` weight and `[C_out]` bias.
    ///
    /// # Panics
    /// If the lengths do not match the shape.
    pub(crate) fn from_pytorch(
        weight: &[f32],
        bias: &[f32],
        [c_out, c_in, kernel]: [usize; 3],
        stride: usize,
        padding: usize,
        geometry: Geometry,
    ) -> Self {
        assert_eq!(weight.len(), c_out * c_in * kernel, "conv1d weight");
        assert_eq!(bias.len(), c_out, "conv1d bias");
        let panels = Panels::pack(c_out, kernel * c_in, geometry.mr, |m, k| {
            let (tap, ci) = (k / c_in, k % c_in);
            weight[(m * c_in + ci) * kernel + tap]
        });
        Self {
            c_in,
            c_out,
            kernel,
            stride: stride.max(1),
            padding,
            geometry,
            panels,
            bias: padded(bias, c_out, geometry.mr),
        }
    }

    /// Output length for an input of `l_in` frames (`0` if the kernel does not fit).
    pub(crate) fn out_len(&self, l_in: usize) -> usize {
        (l_in + 2 * self.padding)
            .checked_sub(self.kernel)
            .map_or(0, |v| v / self.stride + 1)
    }

    /// The convolution of `x` (`[b, l_in, C_in]`) with `finish` applied, as `[b, l_out, C_out]`.
    ///
    /// # Panics
    /// If `x.len() != b·l_in·C_in` or `finish`'s slices are shorter than `C_out` (`b·C_out`).
    pub(crate) fn forward(&self, x: &[f32], b: usize, l_in: usize, finish: Finish<'_>) -> Vec<f32> {
        assert_eq!(x.len(), b * l_in * self.c_in, "conv1d input size");
        let l_out = self.out_len(l_in);
        let mut out = vec![0f32; b * l_out * self.c_out];
        if l_out == 0 || self.c_out == 0 {
            return out;
        }
        let ep = Epilogue::new(&self.bias, self.c_out, self.geometry.mr, finish, b);
        let x_len = l_in * self.c_in;
        let y_len = l_out * self.c_out;
        let one = |bi: usize, xs: &[f32], ys: &mut [f32]| {
            with_scratch(|scratch| {
                kernels::vectorized(ConvOne {
                    scratch,
                    conv: self,
                    x: xs,
                    l_in,
                    l_out,
                    out: ys,
                    epilogue: &ep,
                    b: bi,
                })
            })
        };
        let macs = b * l_out * self.c_out * self.c_in * self.kernel;
        if b > 1 && rayon::current_num_threads() > 1 && macs >= PARALLEL_MACS {
            out.par_chunks_mut(y_len)
                .zip(x.par_chunks(x_len))
                .enumerate()
                .for_each(|(bi, (ys, xs))| one(bi, xs, ys));
        } else {
            for (bi, (ys, xs)) in out.chunks_mut(y_len).zip(x.chunks(x_len)).enumerate() {
                one(bi, xs, ys);
            }
        }
        out
    }
}

/// A `ConvTranspose1d` (groups 1, dilation 1, no output padding) split into its `stride`
/// phases, each a stride-1 panel convolution, on channels-last activations.
#[derive(Debug, Clone)]
pub(crate) struct PanelConvTranspose1d {
    pub c_in: usize,
    pub c_out: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
    geometry: Geometry,
    phases: Vec<Phase>,
    /// `[C_out]`, padded to whole panels.
    bias: Vec<f32>,
}

/// The outputs `o = stride·u + r − padding` of a transposed convolution: `Σ_q x[u − q]·W[r +
/// stride·q]`, `q < taps`, read as one contiguous row of `taps` input frames ending at `u`.
#[derive(Debug, Clone)]
struct Phase {
    r: usize,
    taps: usize,
    /// `[C_out, taps·C_in]`, `k` index `j·C_in + c_in` for input frame `u − (taps − 1) + j`.
    panels: Panels,
}

impl PanelConvTranspose1d {
    /// Packs PyTorch's `[C_in, C_out, k]` weight and `[C_out]` bias.
    ///
    /// # Panics
    /// If the lengths do not match the shape.
    pub(crate) fn from_pytorch(
        weight: &[f32],
        bias: &[f32],
        [c_in, c_out, kernel]: [usize; 3],
        stride: usize,
        padding: usize,
        geometry: Geometry,
    ) -> Self {
        assert_eq!(
            weight.len(),
            c_in * c_out * kernel,
            "conv_transpose1d weight"
        );
        assert_eq!(bias.len(), c_out, "conv_transpose1d bias");
        let stride = stride.max(1);
        let phases = (0..stride)
            .map(|r| {
                let taps = if r < kernel {
                    (kernel - r).div_ceil(stride)
                } else {
                    0
                };
                let panels = Panels::pack(c_out, taps * c_in, geometry.mr, |m, k| {
                    let (j, ci) = (k / c_in, k % c_in);
                    let tap = r + stride * (taps - 1 - j);
                    weight[(ci * c_out + m) * kernel + tap]
                });
                Phase { r, taps, panels }
            })
            .collect();
        Self {
            c_in,
            c_out,
            kernel,
            stride,
            padding,
            geometry,
            phases,
            bias: padded(bias, c_out, geometry.mr),
        }
    }

    /// Output length for an input of `l_in` frames.
    pub(crate) fn out_len(&self, l_in: usize) -> usize {
        ((l_in.max(1) - 1) * self.stride + self.kernel).saturating_sub(2 * self.padding)
    }

    /// The range of `u` whose output `stride·u + r − padding` lies in `[0, l_out)`.
    fn u_range(&self, r: usize, l_out: usize) -> (usize, usize) {
        let (s, p) = (self.stride, self.padding);
        let lo = if r >= p { 0 } else { (p - r).div_ceil(s) };
        let hi = (l_out + p).saturating_sub(r).div_ceil(s);
        (lo, hi.max(lo))
    }

    /// The transposed convolution of `x` (`[b, l_in, C_in]`) plus bias, as `[b, l_out, C_out]`.
    ///
    /// # Panics
    /// If `x.len() != b·l_in·C_in`.
    pub(crate) fn forward(&self, x: &[f32], b: usize, l_in: usize) -> Vec<f32> {
        assert_eq!(x.len(), b * l_in * self.c_in, "conv_transpose1d input size");
        let l_out = self.out_len(l_in);
        let mut out = vec![0f32; b * l_out * self.c_out];
        if l_out == 0 || self.c_out == 0 || l_in == 0 {
            return out;
        }
        let ep = Epilogue::new(&self.bias, self.c_out, self.geometry.mr, Finish::Bias, b);
        let x_len = l_in * self.c_in;
        let y_len = l_out * self.c_out;
        let one = |bi: usize, xs: &[f32], ys: &mut [f32]| {
            with_scratch(|scratch| {
                kernels::vectorized(ConvTransposeOne {
                    scratch,
                    conv: self,
                    x: xs,
                    l_in,
                    l_out,
                    out: ys,
                    epilogue: &ep,
                    b: bi,
                })
            })
        };
        let macs = b * l_in * self.c_out * self.c_in * self.kernel;
        if b > 1 && rayon::current_num_threads() > 1 && macs >= PARALLEL_MACS {
            out.par_chunks_mut(y_len)
                .zip(x.par_chunks(x_len))
                .enumerate()
                .for_each(|(bi, (ys, xs))| one(bi, xs, ys));
        } else {
            for (bi, (ys, xs)) in out.chunks_mut(y_len).zip(x.chunks(x_len)).enumerate() {
                one(bi, xs, ys);
            }
        }
        out
    }
}

/// Bias, scale and shift of every channel, padded to whole panels; the shift per batch
/// element (the time term folded in).
struct Epilogue {
    bias: Vec<f32>,
    mish: bool,
    scale: Vec<f32>,
    /// `[B][C padded]`.
    shift: Vec<f32>,
    c_pad: usize,
}

impl Epilogue {
    fn new(bias: &[f32], c_out: usize, mr: usize, finish: Finish<'_>, b: usize) -> Self {
        let c_pad = c_out.div_ceil(mr) * mr;
        match finish {
            Finish::Bias => Self {
                bias: bias.to_vec(),
                mish: false,
                scale: Vec::new(),
                shift: Vec::new(),
                c_pad,
            },
            Finish::MishAffine {
                scale,
                shift,
                shift_b,
            } => {
                let mut per_b = vec![0f32; b * c_pad];
                for (bi, row) in per_b.chunks_exact_mut(c_pad).enumerate() {
                    for c in 0..c_out {
                        row[c] = shift[c] + shift_b.map_or(0.0, |t| t[bi * c_out + c]);
                    }
                }
                Self {
                    bias: bias.to_vec(),
                    mish: true,
                    scale: padded(scale, c_out, mr),
                    shift: per_b,
                    c_pad,
                }
            }
        }
    }
}

/// One batch element of a [`PanelConv1d`], as one dispatched op.
struct ConvOne<'a> {
    /// This thread's scratch buffer ([`with_scratch`]).
    scratch: &'a mut Vec<f32>,
    conv: &'a PanelConv1d,
    x: &'a [f32],
    l_in: usize,
    l_out: usize,
    out: &'a mut [f32],
    epilogue: &'a Epilogue,
    b: usize,
}

impl WithSimd for ConvOne<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self) {
        let c = self.conv;
        let ci = c.c_in;
        // The zero-padded input, unless there is no padding.
        let padded_x;
        let xp: &[f32] = if c.padding == 0 {
            self.x
        } else {
            let mut v = vec![0f32; (self.l_in + 2 * c.padding) * ci];
            v[c.padding * ci..][..self.l_in * ci].copy_from_slice(self.x);
            padded_x = v;
            &padded_x
        };
        let job = Job {
            x: xp,
            row_stride: c.stride * ci,
            k: c.kernel * ci,
            out_row_stride: c.c_out,
            c_out: c.c_out,
        };
        run_panels::<S>(
            &c.panels,
            c.geometry,
            &job,
            self.l_out,
            self.out,
            self.epilogue,
            self.b,
            self.scratch,
        );
    }
}

/// One batch element of a [`PanelConvTranspose1d`], as one dispatched op.
struct ConvTransposeOne<'a> {
    /// This thread's scratch buffer ([`with_scratch`]).
    scratch: &'a mut Vec<f32>,
    conv: &'a PanelConvTranspose1d,
    x: &'a [f32],
    l_in: usize,
    l_out: usize,
    out: &'a mut [f32],
    epilogue: &'a Epilogue,
    b: usize,
}

impl WithSimd for ConvTransposeOne<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self) {
        let c = self.conv;
        let ci = c.c_in;
        // Input frame u − (taps − 1) + j for every phase's u range, zero outside [0, l_in).
        let ranges: Vec<(usize, usize)> = c
            .phases
            .iter()
            .map(|ph| c.u_range(ph.r, self.l_out))
            .collect();
        let front = c
            .phases
            .iter()
            .zip(&ranges)
            .map(|(ph, &(lo, _))| (ph.taps.saturating_sub(1)).saturating_sub(lo))
            .max()
            .unwrap_or(0);
        let back = ranges
            .iter()
            .map(|&(_, hi)| hi.saturating_sub(self.l_in))
            .max()
            .unwrap_or(0);
        let mut xp = vec![0f32; (front + self.l_in + back) * ci];
        xp[front * ci..][..self.l_in * ci].copy_from_slice(self.x);
        for (ph, &(lo, hi)) in c.phases.iter().zip(&ranges) {
            if hi <= lo {
                continue;
            }
            let o0 = c.stride * lo + ph.r - c.padding;
            let out = &mut self.out[o0 * c.c_out..];
            if ph.taps == 0 {
                // No tap lands on these outputs: the bias alone.
                for u in 0..hi - lo {
                    let row = &mut out[u * c.stride * c.c_out..][..c.c_out];
                    row.copy_from_slice(&self.epilogue.bias[..c.c_out]);
                }
                continue;
            }
            let first = front + lo + 1 - ph.taps;
            let job = Job {
                x: &xp[first * ci..],
                row_stride: ci,
                k: ph.taps * ci,
                out_row_stride: c.stride * c.c_out,
                c_out: c.c_out,
            };
            run_panels::<S>(
                &ph.panels,
                c.geometry,
                &job,
                hi - lo,
                out,
                self.epilogue,
                self.b,
                self.scratch,
            );
        }
    }
}

/// Where a panel product reads and writes: output row `n` is `Σ_k x[n·row_stride + k]·W[m, k]`,
/// stored at `out[n·out_row_stride + m]`.
struct Job<'a> {
    x: &'a [f32],
    row_stride: usize,
    k: usize,
    out_row_stride: usize,
    c_out: usize,
}

/// All panels × all frame tiles of output rows `0 .. rows`. The input rows of every tile are
/// first interleaved into this thread's scratch buffer (`[k][w]` per tile, so that the tile loop
/// reads one contiguous stream per operand), then each panel runs over every tile while it is
/// in cache.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn run_panels<S: Simd>(
    panels: &Panels,
    g: Geometry,
    job: &Job<'_>,
    rows: usize,
    out: &mut [f32],
    ep: &Epilogue,
    b: usize,
    bt: &mut Vec<f32>,
) {
    if rows == 0 {
        return;
    }
    // Weights packed for another vector width (only in tests, which pack for every geometry):
    // the portable tile.
    let vector = g.mr == 2 * <f32 as Scalar>::lanes::<S>() && g.nr <= 12;
    let tiles = rows.div_ceil(g.nr);
    // Tiles of near-equal width: the first `rows % tiles` one frame wider.
    let width = |t: usize| rows / tiles + usize::from(t < rows % tiles);
    let k = job.k;
    {
        bt.clear();
        bt.resize(rows * k, 0.0);
        let mut n = 0;
        for t in 0..tiles {
            let w = width(t);
            let dst = &mut bt[n * k..][..w * k];
            for j in 0..w {
                let src = &job.x[(n + j) * job.row_stride..][..k];
                for (d, &v) in dst[j..].iter_mut().step_by(w).zip(src) {
                    *d = v;
                }
            }
            n += w;
        }
        for p in 0..panels.count() {
            let panel = panels.panel(p);
            let m0 = p * g.mr;
            let fin = TileFinish {
                bias: &ep.bias[m0..],
                scale: if ep.mish { &ep.scale[m0..] } else { &[] },
                shift: if ep.mish {
                    &ep.shift[b * ep.c_pad + m0..]
                } else {
                    &[]
                },
                valid: g.mr.min(job.c_out - m0),
                out_row_stride: job.out_row_stride,
            };
            let mut n = 0;
            for t in 0..tiles {
                let w = width(t);
                let x = &bt[n * k..][..w * k];
                let o = &mut out[n * job.out_row_stride + m0..];
                if !vector {
                    tile_portable(panel, g.mr, w, k, x, o, &fin);
                    n += w;
                    continue;
                }
                match w {
                    1 => tile::<S, 1>(panel, k, x, o, &fin),
                    2 => tile::<S, 2>(panel, k, x, o, &fin),
                    3 => tile::<S, 3>(panel, k, x, o, &fin),
                    4 => tile::<S, 4>(panel, k, x, o, &fin),
                    5 => tile::<S, 5>(panel, k, x, o, &fin),
                    6 => tile::<S, 6>(panel, k, x, o, &fin),
                    7 => tile::<S, 7>(panel, k, x, o, &fin),
                    8 => tile::<S, 8>(panel, k, x, o, &fin),
                    9 => tile::<S, 9>(panel, k, x, o, &fin),
                    10 => tile::<S, 10>(panel, k, x, o, &fin),
                    11 => tile::<S, 11>(panel, k, x, o, &fin),
                    12 => tile::<S, 12>(panel, k, x, o, &fin),
                    _ => unreachable!("geometry {g:?} has no tile of width {w}"),
                }
                n += w;
            }
        }
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `f` with this thread's scratch buffer (the interleaved tile inputs), or a fresh one if
/// it is in use (a rayon thread waiting inside one kernel may run another caller's kernel).
fn with_scratch<R>(f: impl FnOnce(&mut Vec<f32>) -> R) -> R {
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut s) => f(&mut s),
        Err(_) => f(&mut Vec::new()),
    })
}

/// The epilogue of one tile: channel vectors starting at the tile's first channel.
struct TileFinish<'a> {
    bias: &'a [f32],
    /// Empty for [`Finish::Bias`].
    scale: &'a [f32],
    shift: &'a [f32],
    /// Channels of the tile that exist (the last panel may be partly padding).
    valid: usize,
    out_row_stride: usize,
}

/// One register tile: `MR = 2·lanes` output channels × `W` frames, the sums over the job's `k`
/// kept in `2·W` vector registers, then finished and stored.
#[inline(always)]
fn tile<S: Simd, const W: usize>(
    panel: &[f32],
    k: usize,
    x: &[f32],
    out: &mut [f32],
    fin: &TileFinish<'_>,
) {
    let lanes = <f32 as Scalar>::lanes::<S>();
    let mr = 2 * lanes;
    let panel = &panel[..k * mr];
    let x = &x[..k * W];
    let zero = 0f32.splat::<S>();
    let mut acc = [[zero; 2]; W];
    for (a, xk) in panel.chunks_exact(mr).zip(x.chunks_exact(W)) {
        let a0 = load::<S>(a);
        let a1 = load::<S>(&a[lanes..]);
        for j in 0..W {
            let xb = xk[j].splat::<S>();
            acc[j][0] = a0.mul_add(xb, acc[j][0]);
            acc[j][1] = a1.mul_add(xb, acc[j][1]);
        }
    }
    let b0 = load::<S>(fin.bias);
    let b1 = load::<S>(&fin.bias[lanes..]);
    // Room for the widest tile's row (AVX-512: 32 channels).
    let mut row = [0f32; 64];
    for (j, a) in acc.iter().enumerate() {
        store::<S>(&mut row, a[0] + b0);
        store::<S>(&mut row[lanes..], a[1] + b1);
        let row = &mut row[..fin.valid];
        if !fin.scale.is_empty() {
            for ((v, &sc), &sh) in row.iter_mut().zip(fin.scale).zip(fin.shift) {
                *v = mish(*v) * sc + sh;
            }
        }
        out[j * fin.out_row_stride..][..fin.valid].copy_from_slice(row);
    }
}

/// [`tile`] in plain scalar code, for any panel width (weights packed for another CPU).
fn tile_portable(
    panel: &[f32],
    mr: usize,
    w: usize,
    k: usize,
    x: &[f32],
    out: &mut [f32],
    fin: &TileFinish<'_>,
) {
    for j in 0..w {
        for i in 0..fin.valid {
            let mut v = x[..k * w]
                .iter()
                .skip(j)
                .step_by(w)
                .zip(panel.iter().skip(i).step_by(mr))
                .fold(0f32, |s, (&xv, &wv)| wv.mul_add(xv, s))
                + fin.bias[i];
            if !fin.scale.is_empty() {
                v = mish(v) * fin.scale[i] + fin.shift[i];
            }
            out[j * fin.out_row_stride + i] = v;
        }
    }
}

/// One vector from the first `lanes` elements of `v`.
///
/// # Panics
/// If `v` is shorter than a vector.
#[inline(always)]
#[allow(unsafe_code)]
fn load<S: Simd>(v: &[f32]) -> Vector<S, f32> {
    assert!(v.len() >= <f32 as Scalar>::lanes::<S>(), "a whole vector");
    // SAFETY: `v` holds at least one vector's elements (asserted); unaligned loads have no
    // other requirement.
    unsafe { vload_unaligned::<S, f32>(v.as_ptr()) }
}

/// Stores `value` into the first `lanes` elements of `v`.
///
/// # Panics
/// If `v` is shorter than a vector.
#[inline(always)]
#[allow(unsafe_code)]
fn store<S: Simd>(v: &mut [f32], value: Vector<S, f32>) {
    assert!(v.len() >= <f32 as Scalar>::lanes::<S>(), "a whole vector");
    // SAFETY: `v` is exclusively borrowed and holds at least one vector's elements (asserted).
    unsafe { vstore_unaligned::<S, f32>(v.as_mut_ptr(), value) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Backend;
    use crate::kernels::max_abs_diff;
    use crate::rng::Rng;
    use crate::weights::to_host;
    use burn::module::Param;
    use burn::nn::PaddingConfig1d;
    use burn::nn::conv::{Conv1d, ConvTranspose1d};
    use burn::tensor::{Tensor, TensorData};

    fn random(rng: &mut Rng, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| rng.normal() as f32 * scale).collect()
    }

    fn param<const D: usize>(data: &[f32], shape: [usize; D]) -> Param<Tensor<D>> {
        let device = Backend::Flex.device();
        Param::from_tensor(Tensor::from_data(
            TensorData::new(data.to_vec(), shape),
            &device,
        ))
    }

    /// `[b, c, l]` → `[b, l, c]`.
    fn channels_last(x: &[f32], b: usize, c: usize, l: usize) -> Vec<f32> {
        let mut out = vec![0f32; x.len()];
        for bi in 0..b {
            for ci in 0..c {
                for li in 0..l {
                    out[(bi * l + li) * c + ci] = x[(bi * c + ci) * l + li];
                }
            }
        }
        out
    }

    /// This CPU's tile and two others (run by the portable tile when they are not this CPU's).
    fn geometries() -> [Geometry; 3] {
        [
            Geometry::detect(),
            Geometry { mr: 16, nr: 6 },
            Geometry { mr: 32, nr: 12 },
        ]
    }

    #[test]
    fn panel_conv1d_matches_burn_for_strides_tails_batches_and_geometries() {
        let device = Backend::Flex.device();
        let mut rng = Rng::new(3);
        // (c_in, c_out, k, stride, pad, l, b): the UNet's shapes in miniature, channel counts
        // that leave a partial panel, frame counts that leave uneven tiles, a 1×1 head, and one
        // large enough for the batch-parallel path (with more than one rayon thread).
        for (c_in, c_out, k, stride, pad, l, b) in [
            (7, 5, 5, 1, 2, 11, 1),
            (7, 5, 5, 2, 2, 11, 3),
            (9, 4, 1, 1, 0, 6, 1),
            (9, 37, 1, 1, 0, 13, 2),
            (10, 40, 5, 2, 2, 25, 1),
            (24, 33, 3, 1, 1, 50, 1),
            (3, 17, 5, 1, 2, 1, 1),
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
            let lo = want.shape[2];
            let want = channels_last(&want.data, b, c_out, lo);
            let xl = channels_last(&x, b, c_in, l);
            for g in geometries() {
                let packed = PanelConv1d::from_pytorch(&w, &bias, [c_out, c_in, k], stride, pad, g);
                assert_eq!(packed.out_len(l), lo);
                let got = packed.forward(&xl, b, l, Finish::Bias);
                let d = max_abs_diff(&got, &want);
                assert!(
                    d < 1e-4,
                    "conv {c_in}->{c_out} k{k} s{stride} l{l} {g:?}: {d}"
                );

                // The fused epilogue equals the unfused arithmetic.
                let scale = random(&mut rng, c_out, 1.0);
                let shift = random(&mut rng, c_out, 1.0);
                let shift_b = random(&mut rng, b * c_out, 1.0);
                let fused = packed.forward(
                    &xl,
                    b,
                    l,
                    Finish::MishAffine {
                        scale: &scale,
                        shift: &shift,
                        shift_b: Some(&shift_b),
                    },
                );
                let mut expected = got.clone();
                for bi in 0..b {
                    for o in 0..lo {
                        for c in 0..c_out {
                            let v = &mut expected[(bi * lo + o) * c_out + c];
                            *v = mish(*v) * scale[c] + shift[c] + shift_b[bi * c_out + c];
                        }
                    }
                }
                assert!(max_abs_diff(&fused, &expected) < 1e-5);
            }
        }
    }

    #[test]
    fn panel_conv_transpose1d_matches_burn() {
        let device = Backend::Flex.device();
        let mut rng = Rng::new(5);
        for (c_in, c_out, k, stride, pad, l, b) in [
            (6, 4, 4, 2, 1, 7, 1),
            (6, 4, 4, 2, 1, 7, 3),
            (5, 3, 3, 1, 0, 4, 2),
            (5, 19, 3, 2, 0, 5, 1),
            (4, 6, 5, 3, 2, 6, 1),
            (3, 5, 2, 3, 0, 4, 1),
            (96, 96, 4, 2, 1, 25, 1),
            (40, 24, 4, 2, 1, 13, 1),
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
            let lo = want.shape[2];
            let want = channels_last(&want.data, b, c_out, lo);
            let xl = channels_last(&x, b, c_in, l);
            for g in geometries() {
                let packed =
                    PanelConvTranspose1d::from_pytorch(&w, &bias, [c_in, c_out, k], stride, pad, g);
                assert_eq!(packed.out_len(l), lo, "convT k{k} s{stride} p{pad}");
                let got = packed.forward(&xl, b, l);
                let d = max_abs_diff(&got, &want);
                assert!(
                    d < 1e-4,
                    "convT {c_in}->{c_out} k{k} s{stride} p{pad} b{b} {g:?}: {d}"
                );
            }
        }
    }
}
