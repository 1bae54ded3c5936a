//! Channels-last direct convolutions for the UNet's fast path ([`Kernels::Mib`](crate::Kernels::Mib)),
//! on weights packed once into output-channel panels, for one window: the UNet runs them when
//! it fills one window (`unet_packed.rs`) and its batches on the GEMM path (`kernels.rs`), which
//! is faster there. Several windows given here are convolved one after the other.
//!
//! At batch 1 the UNet's products are small and thin: 96–384 output channels, K = C_in·k =
//! 480–3,840, but only N = 13–50 frames. A general GEMM tiles the frames with 16–64-wide register
//! tiles that are partly empty, and re-packs its left operand on every call. Here the layout is
//! turned around:
//!
//! - Activations are **channels-last**, `[B, L, C]`. The im2col row of output frame `n` of a
//!   convolution (stride `s`, kernel `k`, input zero-padded) is then the contiguous slice
//!   `x[n·s·C_in ..][.. k·C_in]` of the padded input.
//! - Weights are packed once at load into panels of [`Geometry::mr`] output channels (two
//!   vectors), `[k·C_in][mr]`. For one window a register tile is one vector of channels × up to
//!   13 frames: each weight streamed from L3 or memory serves
//!   every frame of the UNet's smallest level, the panel's other half then comes from L2, and
//!   the first tile of a panel prefetches the weights ahead.
//! - The vectors run over **output channels** (multiples of 16 in the UNet), not frames, so no
//!   lane is wasted on a 13-frame row. Frames are split into tiles of near-equal width, and each
//!   tile's input rows are interleaved once (`[k][w]`) so that the loop reads two streams.
//! - Bias, Mish, the inference BatchNorm's affine map and the block's time term are applied to
//!   the tile before the one store.
//! - A transposed convolution is split into its `stride` phases: the outputs `o ≡ r − pad
//!   (mod stride)` are a plain stride-1 convolution of the input with the taps `r, r + stride,
//!   …` — again contiguous rows, no col2im, no zeroed output.
//! - Large convolutions are split at a panel into two halves of their output channels, read
//!   in place, so that one window can use two threads ([`PanelConv1d::forward`]).
//!
//! The tile loops are plain Rust on arrays of macerator vectors, compiled inside macerator's
//! run-time dispatch ([`kernels::vectorized`]) for the widest vectors and FMAs of the CPU
//! (AVX-512, AVX2 + FMA, NEON, scalar), with a portable scalar tile for weights packed for
//! another width. The only `unsafe` are the vector load, store and prefetch helpers at the
//! bottom, each on a slice whose length it checks. The speed of the 13-frame loop depends on
//! LLVM keeping its accumulators in registers (BENCHMARKS.md, issue 16: "Tried and rejected").
//!
//! Numerically a panel convolution differs from burn's and PyTorch's by summation order only;
//! the golden tests hold it to the same tolerances (`tests/golden.rs`), and the order does not
//! depend on the threads, so results are the same bits at any thread count.

use crate::fast::kernels::{self, Finish, mish};
use macerator::{Scalar, Simd, Vector, WithSimd, vload_unaligned, vstore_unaligned};

/// The panel width of this CPU: two vectors of output channels (`mr` = twice its f32 lanes:
/// 16 with AVX2, 32 with AVX-512, 8 with NEON). A register tile covers a whole panel or one of
/// its two vector halves ([`run_panels`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Geometry {
    /// Output channels per panel.
    pub mr: usize,
}

impl Geometry {
    /// This CPU's panel width, from macerator's run-time dispatch.
    pub(crate) fn detect() -> Self {
        struct Lanes;
        impl WithSimd for Lanes {
            type Output = usize;
            #[inline(always)]
            fn with_simd<S: Simd>(self) -> usize {
                <f32 as Scalar>::lanes::<S>()
            }
        }
        Self {
            mr: 2 * kernels::vectorized(Lanes),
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

    /// Every panel.
    fn all(&self) -> PanelRows<'_> {
        self.panel_run(0..self.m.div_ceil(self.mr))
    }

    /// Panels `p.start .. p.end`, rows `p.start·mr ..` (the last panel's padding included).
    fn panel_run(&self, p: std::ops::Range<usize>) -> PanelRows<'_> {
        let rows = (p.end * self.mr).min(self.m) - p.start * self.mr;
        PanelRows {
            mr: self.mr,
            k: self.k,
            m: rows,
            data: &self.data[p.start * self.k * self.mr..p.end * self.k * self.mr],
        }
    }
}

/// A run of consecutive panels of [`Panels`], read in place: the whole matrix, or one half of
/// its output channels (the two threads of one window, [`PanelConv1d::forward`]).
#[derive(Debug, Clone, Copy)]
struct PanelRows<'a> {
    mr: usize,
    k: usize,
    /// Rows (output channels) of the run.
    m: usize,
    data: &'a [f32],
}

impl<'a> PanelRows<'a> {
    fn count(&self) -> usize {
        self.m.div_ceil(self.mr)
    }

    /// Panel `p` and every panel after it (what a tile may prefetch).
    fn starting_at(&self, p: usize) -> &'a [f32] {
        &self.data[p * self.k * self.mr..]
    }
}

/// A per-channel vector padded with zeros to whole panels.
fn padded(v: &[f32], m: usize, mr: usize) -> Vec<f32> {
    let mut out = vec![0f32; m.div_ceil(mr) * mr];
    out[..v.len().min(m)].copy_from_slice(&v[..v.len().min(m)]);
    out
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
    /// The panel at which one window's output channels are split in two, one half per thread;
    /// only for convolutions large enough to pay for the split. The halves are read in place.
    split: Option<usize>,
}

/// Convolutions with at least this many weights are split in two halves of their output
/// channels for one window on two threads ([`PanelConv1d::split`]): at 13 frames, about 1 M
/// multiply-adds, 100–300 µs of work per half against a few µs to hand one half to the other
/// thread.
const SPLIT_WEIGHTS: usize = 1 << 16;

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
        let count = c_out.div_ceil(geometry.mr);
        let split = (weight.len() >= SPLIT_WEIGHTS && count >= 2).then_some(count / 2);
        Self {
            c_in,
            c_out,
            kernel,
            stride: stride.max(1),
            padding,
            geometry,
            panels,
            bias: padded(bias, c_out, geometry.mr),
            split,
        }
    }

    /// Output length for an input of `l_in` frames (`0` if the kernel does not fit).
    pub(crate) fn out_len(&self, l_in: usize) -> usize {
        (l_in + 2 * self.padding)
            .checked_sub(self.kernel)
            .map_or(0, |v| v / self.stride + 1)
    }

    /// The convolution of `x` (`[b, l_in, C_in]`) with `finish` applied, as `[b, l_out, C_out]`.
    /// The kernel is built for one window (the UNet's batches take the GEMM path of
    /// `unet_host.rs`); several windows are convolved one after the other.
    ///
    /// # Panics
    /// If `x.len() != b·l_in·C_in` or `finish`'s slices are shorter than `C_out` (`b·C_out`).
    pub(crate) fn forward(&self, x: &[f32], b: usize, l_in: usize, finish: Finish<'_>) -> Vec<f32> {
        assert_eq!(x.len(), b * l_in * self.c_in, "conv1d input size");
        if b == 1 {
            return self.forward_one(x, l_in, finish);
        }
        let l_out = self.out_len(l_in);
        let mut out = Vec::with_capacity(b * l_out * self.c_out);
        for (bi, xs) in x.chunks_exact(l_in * self.c_in.max(1)).enumerate().take(b) {
            out.extend(self.forward_one(xs, l_in, finish.part(bi, self.c_out, 0..self.c_out)));
        }
        out.resize(b * l_out * self.c_out, 0.0);
        out
    }

    /// One window: both halves of the output channels on the two threads of the pool, if the
    /// convolution is split and there are two, else the whole.
    fn forward_one(&self, x: &[f32], l_in: usize, finish: Finish<'_>) -> Vec<f32> {
        let l_out = self.out_len(l_in);
        if l_out == 0 || self.c_out == 0 {
            return vec![0f32; l_out * self.c_out];
        }
        let Some(mid_panel) = self.split.filter(|_| rayon::current_num_threads() > 1) else {
            return self.forward_rows(self.panels.all(), 0, x, l_in, finish);
        };
        // Each half on its own, then the rows joined: the same bits as the whole (each output
        // channel's sum is the same loop).
        let count = self.c_out.div_ceil(self.geometry.mr);
        let mid = mid_panel * self.geometry.mr;
        let (a, b) = rayon::join(
            || {
                let part = finish.part(0, self.c_out, 0..mid);
                self.forward_rows(self.panels.panel_run(0..mid_panel), 0, x, l_in, part)
            },
            || {
                let part = finish.part(0, self.c_out, mid..self.c_out);
                let rows = self.panels.panel_run(mid_panel..count);
                self.forward_rows(rows, mid, x, l_in, part)
            },
        );
        let mut out = Vec::with_capacity(l_out * self.c_out);
        for (ra, rb) in a.chunks_exact(mid).zip(b.chunks_exact(self.c_out - mid)) {
            out.extend_from_slice(ra);
            out.extend_from_slice(rb);
        }
        out
    }

    /// The output channels of `rows` (the first is channel `m0`) of one window, `[l_out, rows.m]`.
    fn forward_rows(
        &self,
        rows: PanelRows<'_>,
        m0: usize,
        x: &[f32],
        l_in: usize,
        finish: Finish<'_>,
    ) -> Vec<f32> {
        let l_out = self.out_len(l_in);
        let mut out = vec![0f32; l_out * rows.m];
        let ep = Epilogue::new(&self.bias[m0..], rows.m, rows.mr, finish);
        with_scratch(|scratch| {
            kernels::vectorized(ConvPart {
                scratch,
                conv: self,
                rows,
                x,
                l_in,
                l_out,
                out: &mut out,
                epilogue: &ep,
            })
        });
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

    /// The transposed convolution of `x` (`[b, l_in, C_in]`) plus bias, as `[b, l_out, C_out]`,
    /// one window after the other.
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
        let ep = Epilogue::new(&self.bias, self.c_out, self.geometry.mr, Finish::Bias);
        for (xs, ys) in x
            .chunks_exact(l_in * self.c_in.max(1))
            .zip(out.chunks_exact_mut(l_out * self.c_out))
        {
            with_scratch(|scratch| {
                kernels::vectorized(ConvTransposePart {
                    scratch,
                    conv: self,
                    x: xs,
                    l_in,
                    l_out,
                    out: ys,
                    epilogue: &ep,
                })
            });
        }
        out
    }
}

/// Bias, scale and shift of every channel, padded to whole panels (the time term folded into
/// the shift).
struct Epilogue {
    bias: Vec<f32>,
    mish: bool,
    scale: Vec<f32>,
    shift: Vec<f32>,
}

impl Epilogue {
    /// For `c_out` channels; `bias` is padded to whole panels of `mr`, `finish`'s slices hold
    /// at least `c_out` channels of one window.
    fn new(bias: &[f32], c_out: usize, mr: usize, finish: Finish<'_>) -> Self {
        let c_pad = c_out.div_ceil(mr) * mr;
        let bias = bias[..c_pad].to_vec();
        match finish {
            Finish::Bias => Self {
                bias,
                mish: false,
                scale: Vec::new(),
                shift: Vec::new(),
            },
            Finish::MishAffine {
                scale,
                shift,
                shift_b,
            } => {
                let mut sum = vec![0f32; c_pad];
                for (c, s) in sum.iter_mut().enumerate().take(c_out) {
                    *s = shift[c] + shift_b.map_or(0.0, |t| t[c]);
                }
                Self {
                    bias,
                    mish: true,
                    scale: padded(scale, c_out, mr),
                    shift: sum,
                }
            }
        }
    }
}

/// One window of the output channels `rows` of a [`PanelConv1d`], as one dispatched op.
struct ConvPart<'a> {
    /// This thread's scratch buffer ([`with_scratch`]).
    scratch: &'a mut Vec<f32>,
    conv: &'a PanelConv1d,
    rows: PanelRows<'a>,
    x: &'a [f32],
    l_in: usize,
    l_out: usize,
    out: &'a mut [f32],
    epilogue: &'a Epilogue,
}

impl WithSimd for ConvPart<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self) {
        let c = self.conv;
        let ci = c.c_in;
        // The zero-padded input, unless there is no padding.
        let lp = self.l_in + 2 * c.padding;
        let padded_x;
        let xp: &[f32] = if c.padding == 0 {
            self.x
        } else {
            let mut v = vec![0f32; lp * ci];
            v[c.padding * ci..][..self.l_in * ci].copy_from_slice(&self.x[..self.l_in * ci]);
            padded_x = v;
            &padded_x
        };
        let segment = Segment {
            x: xp,
            rows: self.l_out,
            out: 0,
        };
        // The whole im2col row of an output frame is one contiguous slice.
        let job = Job {
            row_stride: c.stride * ci,
            k: c.kernel * ci,
            out_row_stride: self.rows.m,
            c_out: self.rows.m,
        };
        run_panels::<S>(
            self.rows,
            &job,
            &segment,
            self.out,
            self.epilogue,
            self.scratch,
        );
    }
}

/// One window of a [`PanelConvTranspose1d`], as one dispatched op.
struct ConvTransposePart<'a> {
    /// This thread's scratch buffer ([`with_scratch`]).
    scratch: &'a mut Vec<f32>,
    conv: &'a PanelConvTranspose1d,
    x: &'a [f32],
    l_in: usize,
    l_out: usize,
    out: &'a mut [f32],
    epilogue: &'a Epilogue,
}

impl WithSimd for ConvTransposePart<'_> {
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
        let lp = front + self.l_in + back;
        let mut xp = vec![0f32; lp * ci];
        xp[front * ci..][..self.l_in * ci].copy_from_slice(&self.x[..self.l_in * ci]);
        for (ph, &(lo, hi)) in c.phases.iter().zip(&ranges) {
            if hi <= lo {
                continue;
            }
            let o0 = c.stride * lo + ph.r - c.padding;
            if ph.taps == 0 {
                // No tap lands on these outputs: the bias alone.
                for u in 0..hi - lo {
                    let at = (o0 + u * c.stride) * c.c_out;
                    self.out[at..][..c.c_out].copy_from_slice(&self.epilogue.bias[..c.c_out]);
                }
                continue;
            }
            let first = front + lo + 1 - ph.taps;
            let segment = Segment {
                x: &xp[first * ci..],
                rows: hi - lo,
                out: o0 * c.c_out,
            };
            let job = Job {
                row_stride: ci,
                k: ph.taps * ci,
                out_row_stride: c.stride * c.c_out,
                c_out: c.c_out,
            };
            run_panels::<S>(
                ph.panels.all(),
                &job,
                &segment,
                self.out,
                self.epilogue,
                self.scratch,
            );
        }
    }
}

/// Output rows `0 .. rows` of one window: row `n` reads `x[n·row_stride ..][.. k]` and is stored
/// at `out[out + n·out_row_stride ..]`.
struct Segment<'a> {
    x: &'a [f32],
    rows: usize,
    out: usize,
}

/// The shape of a panel product: output row `n` of a segment is `Σ_j x[n·row_stride + j]·W[m, j]`
/// (`k` weights per output channel: a convolution's whole im2col row), stored at
/// `out[n·out_row_stride + m]`.
struct Job {
    row_stride: usize,
    k: usize,
    out_row_stride: usize,
    c_out: usize,
}

/// Frames per register tile: one vector of channels × up to 13 frames (13 accumulators), so
/// that every weight loaded serves every frame of the UNet's smallest level.
const NR: usize = 13;

/// All panels × all frame tiles of one window. The input rows of every tile are first
/// interleaved into this thread's scratch buffer (`[k][w]` per tile, so that the tile loop reads
/// one contiguous stream per operand), then each panel runs over every tile while it is in
/// cache: the weights are streamed once per call. The weights stream from L3 or memory once per
/// forward and their bandwidth bounds the layer; a panel's second half is then read from L2.
#[inline(always)]
fn run_panels<S: Simd>(
    panels: PanelRows<'_>,
    job: &Job,
    seg: &Segment<'_>,
    out: &mut [f32],
    ep: &Epilogue,
    bt: &mut Vec<f32>,
) {
    let lanes = <f32 as Scalar>::lanes::<S>();
    let mr = panels.mr;
    // Weights packed for another vector width (only in tests, which pack for every geometry):
    // the portable tile.
    let vector = mr == 2 * lanes;
    let k = job.k;
    // Every tile: (first row, width, offset of its inputs in `bt`), near-equal widths. A tile's
    // inputs are `T[c][f] = x[(n + f)·row_stride + c]`.
    let count = seg.rows.div_ceil(NR);
    let mut tiles = Vec::with_capacity(count);
    let (mut n, mut total) = (0, 0);
    for t in 0..count {
        let w = seg.rows / count + usize::from(t < seg.rows % count);
        tiles.push((n, w, total));
        total += k * w;
        n += w;
    }
    bt.clear();
    bt.resize(total, 0.0);
    for &(n, w, at) in &tiles {
        let rows = |f: usize| &seg.x[(n + f) * job.row_stride..][..k];
        let dst = &mut bt[at..][..k * w];
        match w {
            1 => pack::<1>(dst, rows),
            2 => pack::<2>(dst, rows),
            3 => pack::<3>(dst, rows),
            4 => pack::<4>(dst, rows),
            5 => pack::<5>(dst, rows),
            6 => pack::<6>(dst, rows),
            7 => pack::<7>(dst, rows),
            8 => pack::<8>(dst, rows),
            9 => pack::<9>(dst, rows),
            10 => pack::<10>(dst, rows),
            11 => pack::<11>(dst, rows),
            12 => pack::<12>(dst, rows),
            _ => pack::<13>(dst, rows),
        }
    }
    for p in 0..panels.count() {
        let panel = panels.starting_at(p);
        let m0 = p * mr;
        // Each vector half of the panel that holds channels (one, if the scalar tile takes the
        // whole panel).
        let halves = if vector && m0 + lanes < job.c_out {
            2
        } else {
            1
        };
        for half in 0..halves {
            let ch = m0 + half * lanes;
            for (ti, &(n, w, at)) in tiles.iter().enumerate() {
                let fin = TileFinish {
                    bias: &ep.bias[ch..],
                    scale: if ep.mish { &ep.scale[ch..] } else { &[] },
                    shift: if ep.mish { &ep.shift[ch..] } else { &[] },
                    valid: lanes.min(job.c_out - ch),
                    out_row_stride: job.out_row_stride,
                };
                let x = &bt[at..][..k * w];
                let o = &mut out[seg.out + n * job.out_row_stride + ch..];
                if !vector {
                    let fin = TileFinish {
                        valid: mr.min(job.c_out - m0),
                        ..fin
                    };
                    tile_portable(panel, mr, w, k, x, o, &fin);
                    continue;
                }
                // The first tile of a panel reads it from L3 or memory (and prefetches ahead);
                // the others from L1/L2.
                let far = ti == 0 && half == 0;
                match w {
                    1 => tile::<S, 1>(panel, half, k, far, x, o, &fin),
                    2 => tile::<S, 2>(panel, half, k, far, x, o, &fin),
                    3 => tile::<S, 3>(panel, half, k, far, x, o, &fin),
                    4 => tile::<S, 4>(panel, half, k, far, x, o, &fin),
                    5 => tile::<S, 5>(panel, half, k, far, x, o, &fin),
                    6 => tile::<S, 6>(panel, half, k, far, x, o, &fin),
                    7 => tile::<S, 7>(panel, half, k, far, x, o, &fin),
                    8 => tile::<S, 8>(panel, half, k, far, x, o, &fin),
                    9 => tile::<S, 9>(panel, half, k, far, x, o, &fin),
                    10 => tile::<S, 10>(panel, half, k, far, x, o, &fin),
                    11 => tile::<S, 11>(panel, half, k, far, x, o, &fin),
                    12 => tile::<S, 12>(panel, half, k, far, x, o, &fin),
                    _ => tile::<S, 13>(panel, half, k, far, x, o, &fin),
                }
            }
        }
    }
}

/// `dst[c][f] = rows(f)[c]` for the `F` rows of a tile: written in order, read from `F`
/// sequential streams.
#[inline(always)]
fn pack<'a, const F: usize>(dst: &mut [f32], rows: impl Fn(usize) -> &'a [f32]) {
    let rows: [&[f32]; F] = std::array::from_fn(rows);
    let (dst, _) = dst.as_chunks_mut::<F>();
    let cin = dst.len();
    let rows = rows.map(|r| &r[..cin]);
    for (c, d) in dst.iter_mut().enumerate() {
        for f in 0..F {
            d[f] = rows[f][c];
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

/// One register tile: one vector of output channels (`half` of the panel) × `W` frames, the
/// sums over the whole im2col row (`k` weights, `x` as `[k][W]`) kept in `W` vector registers,
/// then finished and stored. `far`: prefetch the weights ahead ([`PREFETCH_AHEAD`]).
#[inline(always)]
fn tile<S: Simd, const W: usize>(
    panel: &[f32],
    half: usize,
    k: usize,
    far: bool,
    x: &[f32],
    out: &mut [f32],
    fin: &TileFinish<'_>,
) {
    let lanes = <f32 as Scalar>::lanes::<S>();
    let mr = 2 * lanes;
    let pa = &panel[..k * mr];
    let x = &x[..k * W];
    let mut acc = [0f32.splat::<S>(); W];
    for (c, (a, xk)) in pa.chunks_exact(mr).zip(x.chunks_exact(W)).enumerate() {
        if far {
            prefetch(panel, c * mr + PREFETCH_AHEAD);
        }
        let a = load::<S>(&a[half * lanes..]);
        for j in 0..W {
            acc[j] = a.mul_add(xk[j].splat::<S>(), acc[j]);
        }
    }
    finish::<S, W>(acc, out, fin);
}

/// A tile's epilogue: bias, Mish and the affine map, one store per row (only the channels that
/// exist). The biased sums are a new array (`map`): borrowing the tile loop's own array here
/// made LLVM keep its accumulators on the stack, twice the time of a 13-frame tile.
#[inline(always)]
fn finish<S: Simd, const W: usize>(
    acc: [Vector<S, f32>; W],
    out: &mut [f32],
    fin: &TileFinish<'_>,
) {
    // Room for the widest vector (AVX-512: 16 channels).
    let mut row = [0f32; 64];
    let bias = load::<S>(fin.bias);
    let sums = acc.map(|a| a + bias);
    for (j, v) in sums.iter().enumerate() {
        store::<S>(&mut row, *v);
        let row = &mut row[..fin.valid];
        if !fin.scale.is_empty() {
            for ((v, &sc), &sh) in row.iter_mut().zip(fin.scale).zip(fin.shift) {
                *v = mish(*v) * sc + sh;
            }
        }
        out[j * fin.out_row_stride..][..fin.valid].copy_from_slice(row);
    }
}

/// [`tile`] in plain scalar code, for any panel width (weights packed for another CPU), over
/// the whole panel.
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
            let mut v = 0f32;
            for c in 0..k {
                v = panel[c * mr + i].mul_add(x[c * w + j], v);
            }
            v += fin.bias[i];
            if !fin.scale.is_empty() {
                v = mish(v) * fin.scale[i] + fin.shift[i];
            }
            out[j * fin.out_row_stride + i] = v;
        }
    }
}

/// How far ahead of the weights being read a tile prefetches them, in f32 (8 KiB). At batch 1
/// the weights are read once per forward from L3 or memory; the hardware prefetcher alone kept
/// the tile loop waiting on them (measured on a 2-core Zen 3 VM: ≈ 1.3–1.6× the streaming rate
/// of a 13-frame tile with it).
const PREFETCH_AHEAD: usize = 2048;

/// Hints the CPU to fetch `v[at]` into the cache; nothing if `at` is past the end.
#[inline(always)]
#[allow(unsafe_code)]
fn prefetch(v: &[f32], at: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(p) = v.get(at) {
        // SAFETY: a prefetch is a hint: it reads nothing architecturally and cannot fault; the
        // address is an element of `v` anyway. SSE is part of every x86-64 CPU.
        unsafe {
            core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(
                (p as *const f32).cast(),
            )
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (v, at);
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
    use crate::fast::kernels::max_abs_diff;
    use crate::fast::kernels::tests::{param, random};
    use crate::nets::weights::to_host;
    use crate::rng::Rng;
    use burn::nn::PaddingConfig1d;
    use burn::nn::conv::{Conv1d, ConvTranspose1d};
    use burn::tensor::{Tensor, TensorData};

    /// `f` on a rayon pool of `threads` threads.
    fn in_pool<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a rayon pool")
            .install(f)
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

    /// This CPU's panel width and two others (run by the portable tile when they are not this
    /// CPU's).
    fn geometries() -> [Geometry; 3] {
        [Geometry::detect(), Geometry { mr: 8 }, Geometry { mr: 32 }]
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
            // One window large enough to split its channels over two threads.
            (64, 240, 5, 1, 2, 26, 1),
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
                // The same bits on one thread and on two (the batch split).
                for threads in [1, 2] {
                    let again = in_pool(threads, || packed.forward(&xl, b, l, Finish::Bias));
                    assert!(again == got, "{threads} thread(s)");
                }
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
                for threads in [1, 2] {
                    let again = in_pool(threads, || packed.forward(&xl, b, l));
                    assert!(again == got, "{threads} thread(s)");
                }
                assert!(
                    d < 1e-4,
                    "convT {c_in}->{c_out} k{k} s{stride} p{pad} b{b} {g:?}: {d}"
                );
            }
        }
    }
}
