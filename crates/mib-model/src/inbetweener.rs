//! [`Inbetweener`]: the API a game engine or tool embeds. It fills the generated frames of a
//! [`Motion`] (any [`KnownFrames`] mask: several gaps, at any position, clips of any length)
//! with a model bundle, and gives every known frame back bit for bit.
//!
//! # How a fill runs
//! 1. Clips shorter than the model's window are padded to it by repeating their first and last
//!    frame (the copies inherit the edge frame's known flag) and cut back afterwards.
//! 2. Every gap gets a window of `N` frames centred on it (clamped to the clip). Gaps that fit in
//!    a window with context are generated in one batch of windows; a gap longer than the window
//!    is generated in pieces, each piece using the previous one as known context.
//! 3. Each window is prepared exactly as `mib export` prepared the training windows (FORMATS.md
//!    §1): the gap frames are first filled by interpolation (so the trajectory is defined), then
//!    the window is canonicalised (trajectory joint centred in XZ, facing +X at the facing frame,
//!    the rigid transform folded into the trajectory joint's local pose).
//! 4. The trajectory joint's translation on generated frames comes from the position LSTM or
//!    from interpolation ([`RootSource`]); other joints keep their interpolated translations
//!    (their offsets, for joints without position channels).
//! 5. The UNet's input is assembled (FORMATS.md "Input assembly"), the sampler runs from seeded
//!    noise with known frames written back after every step, and the rotations of generated
//!    frames are read back by Gram–Schmidt (unit quaternions by construction).
//! 6. The window is de-canonicalised (the inverse transform) and its generated frames are
//!    written into a copy of the input motion. Quaternion signs of generated frames are made
//!    continuous with the previous frame.

use std::borrow::Cow;
use std::ops::Range;
use std::sync::Mutex;

use burn::tensor::{Tensor, TensorData};
use glam::DVec3;
use mib_core::rotation::{ortho6d_to_quat, quat_to_ortho6d};
use mib_core::window::{ResolvedCanonical, apply_to_trajectory, canonicalize};
use mib_core::{Channel, KnownFrames, Motion, Skeleton, baseline};

use crate::backend::Backend;
use crate::bundle::{Bundle, BundleMeta};
use crate::error::{Error, Result};
use crate::kernels::Kernels;
use crate::sampler::{self, Noise, SamplerKind};
use crate::unet::{UnetVariant, assemble_input};
use crate::weights::to_host;

/// Where the trajectory joint's translation on generated frames comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[non_exhaustive]
pub enum RootSource {
    /// The position LSTM when the bundle has one, else interpolation.
    #[default]
    Auto,
    /// The bundle's position LSTM (an error if it has none).
    Lstm,
    /// Linear interpolation between the nearest known frames.
    Interpolation,
}

/// Options of one fill.
#[derive(Debug, Clone, PartialEq)]
pub struct FillOptions {
    /// Sampler and number of steps (default DDIM, 50 steps).
    pub sampler: SamplerKind,
    /// Seed of the sampler's noise; the same seed gives the same result bit for bit.
    pub seed: u64,
    /// Source of the trajectory joint's translation.
    pub root: RootSource,
    /// burn backend to run on.
    pub backend: Backend,
    /// Implementation of the UNet's layers (default: mib's fused CPU kernels).
    pub kernels: Kernels,
    /// Most windows denoised together in one batch (at least 1).
    pub max_batch: usize,
}

impl Default for FillOptions {
    fn default() -> Self {
        Self {
            sampler: SamplerKind::default(),
            seed: 0,
            root: RootSource::Auto,
            backend: Backend::default(),
            kernels: Kernels::default(),
            max_batch: 16,
        }
    }
}

/// Progress of a fill, reported after every sampler step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Batches of windows finished so far.
    pub batches_done: usize,
    /// Sampler steps finished in the current batch.
    pub step: usize,
    /// Sampler steps per batch.
    pub steps: usize,
}

/// One window to generate: frames `start .. start + N` of the (padded) clip, of which the
/// frames in `accept` are kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Job {
    pub(crate) start: usize,
    pub(crate) accept: Range<usize>,
}

/// A loaded model ready to fill motions. Cheap to share: `fill` takes `&self` and is safe to
/// call from several threads (calls on the same backend run one at a time).
pub struct Inbetweener {
    pub(crate) bytes: Cow<'static, [u8]>,
    meta: BundleMeta,
    skeleton: Skeleton,
    canonical: ResolvedCanonical,
    pub(crate) loaded: Mutex<Vec<(Backend, Bundle)>>,
}

impl std::fmt::Debug for Inbetweener {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Inbetweener")
            .field("meta", &self.meta)
            .finish_non_exhaustive()
    }
}

impl Inbetweener {
    /// Builds an inbetweener from the bytes of a model bundle (FORMATS.md §2). The bundle is
    /// loaded and checked now, on the default backend; another backend is loaded on first use.
    ///
    /// Fails if the bundle is invalid or lacks what filling needs (`skeleton`, `canonical`).
    pub fn from_bytes(bytes: impl Into<Cow<'static, [u8]>>) -> Result<Self> {
        let bytes = bytes.into();
        let backend = Backend::default();
        let bundle = Bundle::from_bytes(&bytes, &backend.device())?;
        let meta = bundle.meta.clone();
        let missing = |field: &str| Error::Metadata {
            key: crate::bundle::BUNDLE_KEY.to_string(),
            message: format!("the bundle has no {field:?}; it cannot fill motions"),
        };
        let sk = meta.skeleton.as_ref().ok_or_else(|| missing("skeleton"))?;
        let can = meta
            .canonical
            .as_ref()
            .ok_or_else(|| missing("canonical"))?;
        let j = sk.names.len();
        let offsets = if sk.offsets.is_empty() {
            vec![DVec3::ZERO; j]
        } else {
            sk.offsets
                .iter()
                .map(|o| DVec3::new(o[0] as f64, o[1] as f64, o[2] as f64))
                .collect()
        };
        // Parents were checked when the metadata was parsed (root −1, parents before children).
        let parents = sk
            .parents
            .iter()
            .map(|&p| usize::try_from(p).ok())
            .collect();
        let six = vec![
            Channel::Xposition,
            Channel::Yposition,
            Channel::Zposition,
            Channel::Zrotation,
            Channel::Xrotation,
            Channel::Yrotation,
        ];
        let skeleton = Skeleton::new(
            sk.names.clone(),
            parents,
            offsets,
            vec![six; j],
            vec![None; j],
        )
        .map_err(|e| Error::Metadata {
            key: crate::bundle::BUNDLE_KEY.to_string(),
            message: format!("skeleton: {e}"),
        })?;
        let f = can.forward_axis;
        let canonical = ResolvedCanonical {
            trajectory_joint: can.trajectory_joint,
            forward_axis: DVec3::new(f[0] as f64, f[1] as f64, f[2] as f64),
            facing_frame: can.facing_frame,
        };
        Ok(Self {
            bytes,
            meta,
            skeleton,
            canonical,
            loaded: Mutex::new(vec![(backend, bundle)]),
        })
    }

    /// The bundle's metadata.
    pub fn meta(&self) -> &BundleMeta {
        &self.meta
    }

    /// Frames per model window.
    pub fn window(&self) -> usize {
        self.meta.unet.window
    }

    /// The longest gap the model was trained for, if the bundle says.
    pub fn max_gap(&self) -> Option<usize> {
        self.meta.max_gap
    }

    /// Whether the bundle has a position LSTM.
    pub fn has_lstm(&self) -> bool {
        self.meta.lstm.is_some()
    }

    /// The skeleton the model was trained for (parents, names, offsets; channels are nominal).
    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// Checks that `skeleton` has the model's joints (names and parents, in order); the error
    /// lists the differing joints.
    pub fn check_skeleton(&self, skeleton: &Skeleton) -> Result<()> {
        let diffs = self.skeleton.topology_differences(skeleton);
        if diffs.is_empty() {
            Ok(())
        } else {
            Err(Error::SkeletonMismatch {
                message: diffs.join("; "),
            })
        }
    }

    /// Fills the generated frames of `motion` (those not known in `known`).
    ///
    /// The motion must have the model's joints in the model's order (see
    /// [`Inbetweener::check_skeleton`]) and at least one known frame. Known frames come back bit
    /// for bit; generated frames get unit-quaternion rotations.
    pub fn fill(&self, motion: &Motion, known: &KnownFrames, opts: &FillOptions) -> Result<Motion> {
        self.fill_with_progress(motion, known, opts, &mut |_| {})
    }

    /// [`Inbetweener::fill`], calling `progress` after every sampler step.
    pub fn fill_with_progress(
        &self,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Motion> {
        self.check_input(motion, known, opts)?;
        if known.generated_count() == 0 {
            return Ok(motion.clone());
        }
        self.with_bundle(opts.backend, |bundle| {
            self.fill_on(bundle, motion, known, opts, progress)
        })
    }

    /// Runs `f` on the bundle loaded on `backend` (loading it on first use), holding the lock
    /// for the duration: calls on the same backend run one at a time.
    pub(crate) fn with_bundle<R>(
        &self,
        backend: Backend,
        f: impl FnOnce(&Bundle) -> Result<R>,
    ) -> Result<R> {
        let mut loaded = self
            .loaded
            .lock()
            .map_err(|_| Error::Fill("a previous fill panicked; the model is unusable".into()))?;
        let i = match loaded.iter().position(|(b, _)| *b == backend) {
            Some(i) => i,
            None => {
                loaded.push((backend, Bundle::from_bytes(&self.bytes, &backend.device())?));
                loaded.len() - 1
            }
        };
        f(&loaded[i].1)
    }

    pub(crate) fn check_input(
        &self,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
    ) -> Result<()> {
        let j = self.meta.unet.n_joints;
        if motion.joints() != j {
            return Err(Error::SkeletonMismatch {
                message: format!("the motion has {} joints, the model {j}", motion.joints()),
            });
        }
        if known.len() != motion.frames() {
            return Err(Error::Fill(format!(
                "the known-frame mask covers {} frames, the motion has {}",
                known.len(),
                motion.frames()
            )));
        }
        if motion.frames() == 0 {
            return Err(Error::Fill("the motion has no frames".into()));
        }
        if known.generated_count() == known.len() {
            return Err(Error::Fill(
                "no known frame: at least one frame must be kept".into(),
            ));
        }
        if !motion.is_finite() {
            return Err(Error::Fill(
                "the motion holds NaN or infinite values".into(),
            ));
        }
        if opts.max_batch == 0 {
            return Err(Error::Fill("max_batch must be at least 1".into()));
        }
        if opts.root == RootSource::Lstm && !self.has_lstm() {
            return Err(Error::Fill(
                "root source \"lstm\" requested, but the bundle has no position LSTM".into(),
            ));
        }
        Ok(())
    }

    fn fill_on(
        &self,
        bundle: &Bundle,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Motion> {
        let n = self.window();
        let (mut work, mut mask, pad_left) = pad_to_window(motion, known, n)?;
        let frames = work.frames();
        let sampler = opts.sampler.build(&bundle.schedule)?;
        let mut noise = Noise::seeded(opts.seed);
        let mut batches_done = 0;
        loop {
            let gaps = KnownFrames::from_mask(mask.clone()).gaps();
            if gaps.is_empty() {
                break;
            }
            let jobs = plan(&gaps, frames, n);
            // The trajectory must be defined on every frame before windows are canonicalised.
            let base = baseline::interpolate(&work, &KnownFrames::from_mask(mask.clone()))?;
            for chunk in jobs.chunks(opts.max_batch) {
                let generated = self.run_batch(
                    bundle,
                    sampler.as_ref(),
                    &base,
                    &mask,
                    chunk,
                    opts,
                    &mut noise,
                    &mut |step, steps| {
                        progress(Progress {
                            batches_done,
                            step,
                            steps,
                        })
                    },
                )?;
                batches_done += 1;
                for (job, win) in chunk.iter().zip(&generated) {
                    for f in job.accept.clone() {
                        work.copy_frame_from(f, win, f - job.start);
                    }
                }
            }
            for job in &jobs {
                for f in job.accept.clone() {
                    mask[f] = true;
                }
            }
        }
        // Known frames stay the caller's bits; only generated frames are written.
        let mut out = motion.clone();
        let j = motion.joints();
        for f in 0..motion.frames() {
            if known.is_known(f) {
                continue;
            }
            out.copy_frame_from(f, &work, f + pad_left);
            if f > 0 {
                for k in 0..j {
                    let prev = out.rotation(f - 1, k);
                    let q = &mut out.rotations_mut()[f * j + k];
                    if prev.dot(*q) < 0.0 {
                        *q = -*q;
                    }
                }
            }
        }
        Ok(out)
    }

    /// Generates the windows of `jobs` in one batch; returns each window (all `N` frames, world
    /// space, generated frames filled).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn run_batch(
        &self,
        bundle: &Bundle,
        sampler: &dyn sampler::Sampler,
        base: &Motion,
        mask: &[bool],
        jobs: &[Job],
        opts: &FillOptions,
        noise: &mut Noise,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Vec<Motion>> {
        let cfg = bundle.unet.config();
        let device = opts.backend.device();
        let n = cfg.window;
        let j = cfg.n_joints;
        let b = jobs.len();
        let traj = self.canonical.trajectory_joint;
        let use_lstm = match opts.root {
            RootSource::Interpolation => false,
            RootSource::Lstm | RootSource::Auto => bundle.lstm.is_some(),
        };

        // Canonical windows, their masks, interpolation and translations.
        let mut wins = Vec::with_capacity(b);
        let mut interps = Vec::with_capacity(b);
        let mut transforms = Vec::with_capacity(b);
        let mut known_bn = Vec::with_capacity(b * n);
        for job in jobs {
            let mut win = base.slice(job.start..job.start + n)?;
            let t = canonicalize(&self.skeleton, &mut win, &self.canonical)?;
            let wk = KnownFrames::from_mask(mask[job.start..job.start + n].to_vec());
            interps.push(baseline::interpolate(&win, &wk)?);
            known_bn.extend_from_slice(wk.as_slice());
            wins.push(win);
            transforms.push(t);
        }

        // Translations X [b][frame][joint]: interpolated, then the LSTM's trajectory joint.
        let mut xs: Vec<Vec<DVec3>> = interps.iter().map(|m| m.translations().to_vec()).collect();
        if use_lstm && let Some(lstm) = &bundle.lstm {
            let residual = lstm.config().residual;
            let mut input = vec![0f32; b * 3 * j * n];
            for (bi, (win, qi)) in wins.iter().zip(&interps).enumerate() {
                for f in 0..n {
                    let known_f = known_bn[bi * n + f];
                    for k in 0..j {
                        let v = if known_f {
                            win.translation(f, k)
                        } else if residual {
                            qi.translation(f, k)
                        } else {
                            DVec3::ZERO
                        };
                        for d in 0..3 {
                            input[(bi * 3 * j + 3 * k + d) * n + f] = v[d] as f32;
                        }
                    }
                }
            }
            let input = Tensor::<3>::from_data(TensorData::new(input, [b, 3 * j, n]), &device);
            let out = to_host(bundle.lstm_forward(input.clone(), opts.kernels)?)?;
            let base_in = to_host(input)?;
            for (bi, x) in xs.iter_mut().enumerate() {
                for f in 0..n {
                    if known_bn[bi * n + f] {
                        continue;
                    }
                    let mut v = DVec3::ZERO;
                    for d in 0..3 {
                        let idx = (bi * 3 * j + 3 * traj + d) * n + f;
                        let base_v = if residual { base_in.data[idx] } else { 0.0 };
                        v[d] = (base_v + out.data[idx]) as f64;
                    }
                    x[f * j + traj] = v;
                }
            }
        }

        // UNet terms, channels-first [b, C, n].
        let c6 = 6 * j;
        let scale = cfg.residual_scale;
        let mut x0 = vec![0f32; b * c6 * n];
        let mut qi6 = vec![0f32; b * c6 * n];
        for bi in 0..b {
            for f in 0..n {
                for k in 0..j {
                    let q = quat_to_ortho6d(wins[bi].rotation(f, k));
                    let qi = quat_to_ortho6d(interps[bi].rotation(f, k));
                    for d in 0..6 {
                        let idx = (bi * c6 + 6 * k + d) * n + f;
                        qi6[idx] = qi[d] as f32;
                        x0[idx] = if cfg.residual {
                            // Known frames: Q_interp is Q itself, the residual exactly 0.
                            0.0
                        } else {
                            q[d] as f32
                        };
                    }
                }
            }
        }
        let cond_pre = (cfg.variant == UnetVariant::Cond).then(|| {
            let mut v = vec![0f32; b * 3 * j * n];
            for (bi, x) in xs.iter().enumerate() {
                for f in 0..n {
                    for k in 0..j {
                        for d in 0..3 {
                            v[(bi * 3 * j + 3 * k + d) * n + f] = x[f * j + k][d] as f32;
                        }
                    }
                }
            }
            Tensor::<3>::from_data(TensorData::new(v, [b, 3 * j, n]), &device)
        });
        let cond_post = cfg.residual.then(|| {
            let mut v = Vec::with_capacity(b * (c6 + 1) * n);
            for bi in 0..b {
                v.extend_from_slice(&qi6[bi * c6 * n..(bi + 1) * c6 * n]);
                v.extend(
                    known_bn[bi * n..(bi + 1) * n]
                        .iter()
                        .map(|&k| if k { 1.0f32 } else { 0.0 }),
                );
            }
            Tensor::<3>::from_data(TensorData::new(v, [b, c6 + 1, n]), &device)
        });

        let x0_t = Tensor::<3>::from_data(TensorData::new(x0, [b, c6, n]), &device);
        let known_t = sampler::known_mask(&known_bn, [b, c6, n], &device)?;
        let steps = sampler.timesteps().len();
        let mut denoise = |x: Tensor<3>, t: usize| {
            let input = assemble_input(cond_pre.as_ref(), x, cond_post.as_ref());
            bundle.unet_forward(input, &vec![t as f32; b], opts.kernels)
        };
        let out = sampler::sample(
            sampler,
            cfg.prediction,
            &mut denoise,
            &x0_t,
            &known_t,
            noise,
            &mut |i, _| progress(i + 1, steps),
        )?;
        let out = to_host(out)?;

        // Back to motions: generated frames from the sample, then de-canonicalised.
        let mut result = Vec::with_capacity(b);
        for (bi, (mut win, t)) in wins.into_iter().zip(transforms).enumerate() {
            for f in 0..n {
                if known_bn[bi * n + f] {
                    continue;
                }
                for k in 0..j {
                    let mut v = [0f64; 6];
                    for (d, vd) in v.iter_mut().enumerate() {
                        let idx = (bi * c6 + 6 * k + d) * n + f;
                        let x = out.data[idx] as f64;
                        *vd = if cfg.residual {
                            qi6[idx] as f64 + x / scale
                        } else {
                            x
                        };
                    }
                    win.rotations_mut()[f * j + k] = ortho6d_to_quat(v);
                    win.translations_mut()[f * j + k] = xs[bi][f * j + k];
                }
            }
            apply_to_trajectory(
                &self.skeleton,
                &mut win,
                self.canonical.trajectory_joint,
                t.inverse(),
            );
            result.push(win);
        }
        Ok(result)
    }
}

/// Pads a clip shorter than `n` frames to `n` by repeating its first and last frames (half the
/// padding on each side); the copies inherit the edge frames' known flags. Returns the padded
/// motion, its mask and the number of frames added in front.
fn pad_to_window(
    motion: &Motion,
    known: &KnownFrames,
    n: usize,
) -> Result<(Motion, Vec<bool>, usize)> {
    let frames = motion.frames();
    if frames >= n {
        return Ok((motion.clone(), known.as_slice().to_vec(), 0));
    }
    let left = (n - frames) / 2;
    let j = motion.joints();
    let mut rot = Vec::with_capacity(n * j);
    let mut pos = Vec::with_capacity(n * j);
    let mut mask = Vec::with_capacity(n);
    for f in 0..n {
        let src = f.saturating_sub(left).min(frames - 1);
        rot.extend_from_slice(motion.frame_rotations(src));
        pos.extend_from_slice(motion.frame_translations(src));
        mask.push(known.is_known(src));
    }
    Ok((Motion::new(j, motion.frame_time(), rot, pos)?, mask, left))
}

/// Chooses the windows for one round: a window centred on every gap that fits in it with
/// context; for a longer gap, a window starting a quarter window before it, keeping the part of
/// the gap that has at least a quarter window of generated frames after it (or the whole rest,
/// when the gap ends inside the window).
fn plan(gaps: &[Range<usize>], frames: usize, n: usize) -> Vec<Job> {
    let last_start = frames - n;
    let tail = n / 4;
    gaps.iter()
        .map(|g| {
            let len = g.end - g.start;
            if len + 2 <= n {
                let start = g.start.saturating_sub((n - len) / 2).min(last_start);
                Job {
                    start,
                    accept: g.clone(),
                }
            } else {
                let start = g.start.saturating_sub(tail).min(last_start);
                let window_end = start + n;
                let end = if g.end <= window_end {
                    g.end
                } else if window_end - tail > g.start {
                    window_end - tail
                } else {
                    window_end
                };
                Job {
                    start,
                    accept: g.start..end.min(g.end),
                }
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::tests::{small_bundle_bytes, small_meta};
    use glam::DQuat;

    fn motion(frames: usize) -> Motion {
        let j = 3;
        let mut rot = Vec::new();
        let mut pos = Vec::new();
        for f in 0..frames {
            let a = 0.05 * f as f64;
            rot.extend([
                DQuat::from_rotation_y(a),
                DQuat::from_rotation_x(0.3 * a.sin()),
                DQuat::from_rotation_z(0.2 * a.cos()),
            ]);
            pos.extend([
                DVec3::new(10.0 * a, 90.0, 3.0 * f as f64),
                DVec3::new(0.0, 1.0, 0.0),
                DVec3::new(0.0, 1.0, 0.0),
            ]);
        }
        Motion::new(j, 1.0 / 30.0, rot, pos).expect("valid")
    }

    fn small(with_lstm: bool) -> Inbetweener {
        Inbetweener::from_bytes(small_bundle_bytes(&small_meta(with_lstm))).expect("valid bundle")
    }

    fn check_fill(m: &Motion, known: &KnownFrames, out: &Motion) {
        assert_eq!(out.frames(), m.frames());
        for f in 0..m.frames() {
            for k in 0..m.joints() {
                if known.is_known(f) {
                    let (a, b) = (out.rotation(f, k), m.rotation(f, k));
                    assert_eq!(
                        a.to_array().map(f64::to_bits),
                        b.to_array().map(f64::to_bits)
                    );
                    let (a, b) = (out.translation(f, k), m.translation(f, k));
                    assert_eq!(
                        a.to_array().map(f64::to_bits),
                        b.to_array().map(f64::to_bits)
                    );
                } else {
                    let q = out.rotation(f, k);
                    assert!(
                        q.is_finite() && (q.length() - 1.0).abs() < 1e-9,
                        "frame {f}"
                    );
                    assert!(out.translation(f, k).is_finite());
                }
            }
        }
    }

    #[test]
    fn plans_cover_every_gap() {
        assert_eq!(
            plan(&[10..15], 100, 50),
            vec![Job {
                start: 0,
                accept: 10..15
            }]
        );
        assert_eq!(plan(&[60..70], 100, 50)[0].start, 40);
        assert_eq!(plan(&[90..100], 100, 50)[0].start, 50);
        // A gap longer than the window is taken in pieces.
        let p = plan(&[5..95], 100, 50);
        assert_eq!(p[0].start, 0);
        assert_eq!(p[0].accept, 5..38);
    }

    #[test]
    fn fill_keeps_known_frames_and_is_deterministic() {
        for with_lstm in [false, true] {
            let inb = small(with_lstm);
            let m = motion(120);
            let known = KnownFrames::from_gaps(120, &[3..9, 40..55, 100..119]).expect("valid");
            let opts = FillOptions {
                sampler: SamplerKind::Ddim { steps: 4 },
                seed: 9,
                ..FillOptions::default()
            };
            let a = inb.fill(&m, &known, &opts).expect("fills");
            check_fill(&m, &known, &a);
            let b = inb.fill(&m, &known, &opts).expect("fills");
            assert_eq!(a, b, "same seed, same result");
            let c = inb
                .fill(
                    &m,
                    &known,
                    &FillOptions {
                        seed: 10,
                        ..opts.clone()
                    },
                )
                .expect("fills");
            assert_ne!(a, c, "another seed, another result");
        }
    }

    #[test]
    fn short_clips_long_gaps_and_edges() {
        let inb = small(true);
        let opts = FillOptions {
            sampler: SamplerKind::Ddim { steps: 2 },
            ..FillOptions::default()
        };
        // Shorter than the window.
        let m = motion(20);
        let known = KnownFrames::from_gaps(20, &[5..12]).expect("valid");
        check_fill(&m, &known, &inb.fill(&m, &known, &opts).expect("fills"));
        // Only two keyframes in a long clip: gaps longer than the window.
        let m = motion(130);
        let known = KnownFrames::from_keyframes(130, &[0, 129]).expect("valid");
        check_fill(&m, &known, &inb.fill(&m, &known, &opts).expect("fills"));
        // Gaps touching both ends.
        let known = KnownFrames::from_gaps(130, &[0..4, 125..130]).expect("valid");
        check_fill(&m, &known, &inb.fill(&m, &known, &opts).expect("fills"));
        // Nothing to fill.
        let all = KnownFrames::all(130);
        assert_eq!(inb.fill(&m, &all, &opts).expect("no-op"), m);
    }

    #[test]
    fn both_backends_and_ddpm_run() {
        let inb = small(false);
        let m = motion(60);
        let known = KnownFrames::from_gaps(60, &[20..30]).expect("valid");
        for backend in Backend::ALL {
            for sampler in [SamplerKind::Ddpm, SamplerKind::Ddim { steps: 3 }] {
                let opts = FillOptions {
                    sampler,
                    backend,
                    root: RootSource::Interpolation,
                    ..FillOptions::default()
                };
                check_fill(&m, &known, &inb.fill(&m, &known, &opts).expect("fills"));
            }
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let inb = small(false);
        let m = motion(60);
        let opts = FillOptions::default();
        let none = KnownFrames::from_mask(vec![false; 60]);
        assert!(matches!(inb.fill(&m, &none, &opts), Err(Error::Fill(_))));
        let short = KnownFrames::all(59);
        assert!(matches!(inb.fill(&m, &short, &opts), Err(Error::Fill(_))));
        let known = KnownFrames::from_gaps(60, &[20..30]).expect("valid");
        let lstm = FillOptions {
            root: RootSource::Lstm,
            ..FillOptions::default()
        };
        assert!(matches!(inb.fill(&m, &known, &lstm), Err(Error::Fill(_))));
        let two = Motion::new(
            2,
            1.0 / 30.0,
            vec![DQuat::IDENTITY; 4],
            vec![DVec3::ZERO; 4],
        )
        .expect("valid");
        assert!(matches!(
            inb.fill(&two, &KnownFrames::all(2), &opts),
            Err(Error::SkeletonMismatch { .. })
        ));
        let mut nan = m.clone();
        nan.translations_mut()[5].x = f64::NAN;
        assert!(matches!(inb.fill(&nan, &known, &opts), Err(Error::Fill(_))));
        let zero_batch = FillOptions {
            max_batch: 0,
            ..FillOptions::default()
        };
        assert!(inb.fill(&m, &known, &zero_batch).is_err());
    }
}
