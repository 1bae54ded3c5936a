//! [`Inbetweener`]: the API a game engine or tool embeds. It fills the generated frames of a
//! [`Motion`] (any [`KnownFrames`] mask: several gaps, at any position, clips of any length)
//! with a model bundle, and gives every known frame back bit for bit.
//!
//! # How a fill runs
//! 1. [`Inbetweener::check`] applies every rule to the motion, the mask and the options — the
//!    same rules for every front end (the CLI, the viewer, an engine): the model's joints, at
//!    least one known frame, finite values, the clip's first and last frames kept (unless
//!    [`GapPolicy::Any`]), and under [`GapPolicy::Trained`] gaps no longer than the model's.
//! 2. The fill is planned (`plan.rs`): short clips are padded to the model's window, every gap
//!    gets a window, and gaps longer than a window are taken in overlapping pieces over several
//!    rounds, their trajectory planned between their keys first.
//! 3. Each batch of windows runs through the networks (`window_batch.rs`): canonicalised as the
//!    training windows were, the trajectory from the position LSTM ([`RootSource`]), the
//!    rotations sampled by the UNet, de-canonicalised.
//! 4. Generated frames are written into a copy of the input motion, their quaternion signs made
//!    continuous with the previous frame.
//! 5. The clean-up ([`FillOptions::cleanup`], on by default) puts the feet on the ground and makes
//!    the generated frames continue the keyframes' velocities (`mib_core::cleanup`).

use std::fmt;
use std::ops::Range;
use std::sync::{Arc, Mutex};

use glam::DVec3;
use mib_core::rotation::align_to_previous_frame;
use mib_core::window::ResolvedCanonical;
use mib_core::{
    Contacts, FeetCleanup, Ground, HumanoidMap, KnownFrames, Motion, Rig, Skeleton, baseline,
    clean_feet,
};

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::fill::options::{
    FillOptions, GapPolicy, HERMITE_ROTATION_SCALE, RootSource, check_gap_ends,
};
use crate::fill::plan::{Job, Padded, in_pieces, pad_to_window, plan, root_plan};
use crate::fill::window_batch::BatchContext;
use crate::model::bundle::{BUNDLE_KEY, Bundle, BundleMeta};
use crate::nets::unet::ResidualBase;
use crate::sampling::sampler::{Noise, SamplerKind};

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

/// A loaded model ready to fill motions.
///
/// `Inbetweener` is `Send + Sync`: share one (`&Inbetweener`, `Arc<Inbetweener>`) between
/// threads, and fills on several threads run at the same time. The weights are read-only and
/// shared; each thread keeps its own scratch buffers. A fill's result depends only on its input
/// and options, never on which thread runs it or what runs beside it.
pub struct Inbetweener {
    meta: BundleMeta,
    skeleton: Skeleton,
    canonical: ResolvedCanonical,
    /// The humanoid map of the model's skeleton, when it is one (for the clean-up).
    pub(crate) humanoid: Option<HumanoidMap>,
    /// The bundle on each backend used so far, the first the one loaded; the others share its
    /// packed networks ([`Bundle::to_device`]). The lock is held only to find or copy one,
    /// never during a fill.
    loaded: Mutex<Vec<(Backend, Arc<Bundle>)>>,
}

impl fmt::Debug for Inbetweener {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Inbetweener")
            .field("meta", &self.meta)
            .finish_non_exhaustive()
    }
}

impl Inbetweener {
    /// Builds an inbetweener from the bytes of a model bundle (FORMATS.md §2). The bundle is
    /// loaded and checked now, on the default backend, and the bytes are not kept; another
    /// backend gets a copy of the reference modules on first use.
    ///
    /// Fails if the bundle is invalid or lacks what filling needs (`skeleton`, `canonical`).
    pub fn from_bytes(bytes: impl AsRef<[u8]>) -> Result<Self> {
        let backend = Backend::default();
        let bundle = Bundle::from_bytes(bytes.as_ref(), &backend.device())?;
        let meta = bundle.meta().clone();
        let missing = |field: &str| Error::Metadata {
            key: BUNDLE_KEY.to_string(),
            message: format!("the bundle has no {field:?}; it cannot fill motions"),
        };
        let skeleton = meta.skeleton.clone().ok_or_else(|| missing("skeleton"))?;
        let canonical = meta.canonical.ok_or_else(|| missing("canonical"))?;
        let humanoid = HumanoidMap::detect(&skeleton, None).ok();
        Ok(Self {
            meta,
            skeleton,
            canonical,
            humanoid,
            loaded: Mutex::new(vec![(backend, Arc::new(bundle))]),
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

    /// The longest gap a fill accepts under [`GapPolicy::Trained`]: the bundle's `max_gap`, or
    /// the window less one known frame on each side when the bundle does not say.
    pub fn max_gap(&self) -> usize {
        self.meta.max_gap.unwrap_or(self.window().saturating_sub(2))
    }

    /// Whether the bundle has a position LSTM.
    pub fn has_lstm(&self) -> bool {
        self.meta.lstm.is_some()
    }

    /// Network evaluations per window batch of `sampler` on this model's schedule.
    pub fn sampler_steps(&self, sampler: SamplerKind) -> usize {
        sampler.steps(self.meta.schedule.steps)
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

    /// [`Inbetweener::check`] on the model's own skeleton: the motion has the model's joint
    /// count and finite values, the mask covers it with at least one known frame, the options
    /// fit the model, the clip's first and last frames known (unless [`GapPolicy::Any`]), and
    /// under [`GapPolicy::Trained`] every gap at most [`Inbetweener::max_gap`] frames long.
    pub(crate) fn check_model(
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
        let frames = motion.frames();
        if known.len() != frames {
            return Err(Error::Fill(format!(
                "the known-frame mask covers {} frames, the motion has {frames}",
                known.len(),
            )));
        }
        if frames == 0 {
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
        opts.validate(&self.meta)?;
        let gaps = known.ranges();
        if opts.gaps != GapPolicy::Any {
            check_gap_ends(&gaps, frames)?;
        }
        if opts.gaps == GapPolicy::Trained {
            let max_gap = self.max_gap();
            for g in gaps {
                if g.len() > max_gap {
                    return Err(Error::GapTooLong {
                        message: format!(
                            "gap {g} is {} frames long; the model supports gaps of at most \
                             {max_gap} frames",
                            g.len()
                        ),
                        max_frames: max_gap,
                    });
                }
            }
        }
        Ok(())
    }

    /// [`Inbetweener::fill_with_progress`] on the model's own skeleton: the motion's joints are
    /// the model's, in the model's order (see [`Inbetweener::check_skeleton`]).
    pub(crate) fn fill_model(
        &self,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Motion> {
        self.check_model(motion, known, opts)?;
        if known.generated_count() == 0 {
            return Ok(motion.clone());
        }
        let mut out = self.with_bundle(opts.backend, |bundle| {
            self.fill_on(bundle, motion, known, opts, progress)
        })?;
        if let Some(cleanup) = &opts.cleanup {
            self.clean_up_model(&mut out, known, cleanup)?;
        }
        Ok(out)
    }

    /// The model skeleton's up direction and units: its calibration's world up (Y without
    /// one), in centimetres (the unit of the skeletons mib's models are trained on).
    pub(crate) fn model_ground(&self) -> Ground {
        let up = self
            .meta
            .humanoid
            .as_ref()
            .and_then(|h| mib_core::retarget::Calibration::try_from(h).ok())
            .map(|c| c.world_up.inverse() * DVec3::Y)
            .unwrap_or(DVec3::Y);
        Ground::new(up, 1.0).unwrap_or_default()
    }

    /// [`Inbetweener::clean_up`] on the model's own skeleton; `None` (and nothing changed) when
    /// the model's skeleton is not a humanoid.
    pub(crate) fn clean_up_model(
        &self,
        motion: &mut Motion,
        known: &KnownFrames,
        cleanup: &FeetCleanup,
    ) -> Result<Option<Contacts>> {
        let Some(map) = &self.humanoid else {
            return Ok(None);
        };
        let cleanup = self.for_base(cleanup, Rig::Model);
        let ground = self.model_ground();
        let contacts = clean_feet(&self.skeleton, map, &ground, motion, known, &cleanup)?;
        Ok(Some(contacts))
    }

    /// `cleanup` for this model's fills on a `rig`: on the model's own proportions, a model
    /// trained on the Hermite base continues the keys' angular velocity itself, and stage 1 of
    /// the clean-up takes [`HERMITE_ROTATION_SCALE`] of its rotation shares. On a retargeted
    /// rig the keys' velocity is a better guess near them than the retargeted fill's, and the
    /// shares stay whole (MODEL_CARD.md, "Sixth session").
    pub(crate) fn for_base(&self, cleanup: &FeetCleanup, rig: Rig) -> FeetCleanup {
        match (self.meta.unet.base, rig) {
            (ResidualBase::Slerp, _) | (_, Rig::Retargeted) => *cleanup,
            (ResidualBase::Hermite | ResidualBase::Hermite2, Rig::Model | Rig::Auto) => {
                FeetCleanup {
                    rotation_scale: cleanup.rotation_scale * HERMITE_ROTATION_SCALE,
                    ..*cleanup
                }
            }
        }
    }

    /// Fills every motion of `motions`, each on the model's own skeleton (generated frames:
    /// those not known in the matching entry of `knowns`). Motions of exactly one model window whose first and last frames are known
    /// are batched together, `max_batch` windows per network call, each window generating all
    /// of its gaps at once; any other motion is filled on its own with
    /// [`Inbetweener::fill`] on [`Target::Model`](crate::Target::Model). Known frames come back
    /// bit for bit. `progress` receives the number of motions finished so far. The result
    /// depends on the seed and on how motions are grouped into batches, deterministically.
    pub fn fill_many(
        &self,
        motions: &[Motion],
        knowns: &[KnownFrames],
        opts: &FillOptions,
        progress: &mut dyn FnMut(usize),
    ) -> Result<Vec<Motion>> {
        if motions.len() != knowns.len() {
            return Err(Error::Fill(format!(
                "{} motions but {} masks",
                motions.len(),
                knowns.len()
            )));
        }
        let n = self.window();
        let batchable = |m: &Motion, k: &KnownFrames| {
            m.frames() == n && k.len() == n && k.is_known(0) && k.is_known(n - 1)
        };
        let mut out: Vec<Option<Motion>> = vec![None; motions.len()];
        let mut done = 0;
        // Motions that do not fit the batched path, one by one.
        for (i, (m, k)) in motions.iter().zip(knowns).enumerate() {
            if !batchable(m, k) {
                out[i] = Some(self.fill_model(m, k, opts, &mut |_| {})?);
                done += 1;
                progress(done);
            }
        }
        let batch: Vec<usize> = (0..motions.len())
            .filter(|&i| batchable(&motions[i], &knowns[i]))
            .collect();
        if !batch.is_empty() {
            // Check every input exactly as `fill` does before doing any work.
            for &i in &batch {
                self.check_model(&motions[i], &knowns[i], opts)?;
            }
            self.with_bundle(opts.backend, |bundle| {
                let sampler = opts.sampler.build(bundle.schedule())?;
                let ctx = self.context(bundle, sampler.as_ref(), opts);
                let mut noise = Noise::seeded(opts.seed);
                for chunk in batch.chunks(opts.max_batch) {
                    let windows = fill_chunk(&ctx, motions, knowns, chunk, &mut noise)?;
                    for (&i, mut w) in chunk.iter().zip(windows) {
                        if let Some(cleanup) = &opts.cleanup {
                            self.clean_up_model(&mut w, &knowns[i], cleanup)?;
                        }
                        out[i] = Some(w);
                        done += 1;
                    }
                    progress(done);
                }
                Ok(())
            })?;
        }
        out.into_iter()
            .map(|m| m.ok_or_else(|| Error::Fill("a motion was not filled".into())))
            .collect()
    }

    /// Runs `f` on the bundle on `backend`, copying the loaded one there on first use. The lock
    /// is held only to find or copy the bundle: calls run `f` concurrently.
    fn with_bundle<R>(&self, backend: Backend, f: impl FnOnce(&Bundle) -> Result<R>) -> Result<R> {
        let bundle = {
            let mut loaded = self.loaded.lock().map_err(|_| {
                Error::Fill("a model load panicked on another thread; the model is unusable".into())
            })?;
            match loaded.iter().find(|(b, _)| *b == backend) {
                Some((_, bundle)) => Arc::clone(bundle),
                None => {
                    let first = loaded.first().ok_or_else(|| {
                        Error::Fill("the model was never loaded; it is unusable".into())
                    })?;
                    let bundle = Arc::new(first.1.to_device(&backend.device()));
                    loaded.push((backend, Arc::clone(&bundle)));
                    bundle
                }
            }
        };
        f(&bundle)
    }

    fn context<'a>(
        &'a self,
        bundle: &'a Bundle,
        sampler: &'a dyn crate::sampling::sampler::Sampler,
        opts: &'a FillOptions,
    ) -> BatchContext<'a> {
        BatchContext {
            bundle,
            skeleton: &self.skeleton,
            canonical: &self.canonical,
            sampler,
            opts,
        }
    }

    /// The rounds of a fill (see `plan.rs`): each round generates a window for every remaining
    /// gap, in batches, and marks the accepted frames known.
    fn fill_on(
        &self,
        bundle: &Bundle,
        motion: &Motion,
        known: &KnownFrames,
        opts: &FillOptions,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Motion> {
        let n = self.window();
        let Padded {
            motion: mut work,
            known: mut mask,
            left,
        } = pad_to_window(motion, known, n)?;
        let frames = work.frames();
        let sampler = opts.sampler.build(bundle.schedule())?;
        let ctx = self.context(bundle, sampler.as_ref(), opts);
        let mut noise = Noise::seeded(opts.seed);
        let mut batches_done = 0;
        // Gaps taken in pieces get their trajectory planned over the whole gap first (see
        // `root_plan`): the keys' velocities for the LSTM's trajectory, the straight line for
        // interpolation's.
        let traj = self.canonical.trajectory_joint;
        let velocities = opts.root != RootSource::Interpolation && self.has_lstm();
        let up = self.model_ground().up;
        let planned: Vec<(Range<usize>, Vec<DVec3>)> = mask
            .gaps()
            .into_iter()
            .filter(|g| in_pieces(g, n))
            .filter_map(|g| root_plan(&work, &mask, &g, traj, up, velocities).map(|p| (g, p)))
            .collect();
        let j = work.joints();
        loop {
            let gaps = mask.gaps();
            if gaps.is_empty() {
                break;
            }
            let jobs = plan(&gaps, frames, n);
            // The trajectory must be defined on every frame before windows are canonicalised.
            let base = baseline::interpolate(&work, &mask)?;
            for chunk in jobs.chunks(opts.max_batch) {
                let generated = ctx.run(&base, &mask, chunk, &mut noise, &mut |step, steps| {
                    progress(Progress {
                        batches_done,
                        step,
                        steps,
                    })
                })?;
                batches_done += 1;
                for (job, win) in chunk.iter().zip(&generated) {
                    for f in job.accept.clone() {
                        work.copy_frame_from(f, win, f - job.start)?;
                    }
                    for (g, p) in &planned {
                        for f in job.accept.start.max(g.start)..job.accept.end.min(g.end) {
                            work.translations_mut()[f * j + traj] = p[f - g.start];
                        }
                    }
                }
            }
            for job in &jobs {
                mask.set_known(job.accept.clone());
            }
        }
        // Known frames stay the caller's bits; only generated frames are written.
        let mut out = motion.clone();
        for f in known.generated() {
            out.copy_frame_from(f, &work, f + left)?;
            align_to_previous_frame(out.rotations_mut(), j, f);
        }
        Ok(out)
    }
}

/// One batch of [`Inbetweener::fill_many`]: window-length motions laid end to end, so that the
/// window batch sees one window per motion.
fn fill_chunk(
    ctx: &BatchContext<'_>,
    motions: &[Motion],
    knowns: &[KnownFrames],
    chunk: &[usize],
    noise: &mut Noise,
) -> Result<Vec<Motion>> {
    let first = &motions[chunk[0]];
    let (n, j) = (first.frames(), first.joints());
    let mut rot = Vec::with_capacity(chunk.len() * n * j);
    let mut pos = Vec::with_capacity(chunk.len() * n * j);
    let mut jobs = Vec::with_capacity(chunk.len());
    for (slot, &i) in chunk.iter().enumerate() {
        // Each window's gaps lie strictly inside it, so interpolating window by window is the
        // same as interpolating the concatenation.
        let interp = baseline::interpolate(&motions[i], &knowns[i])?;
        rot.extend_from_slice(interp.rotations());
        pos.extend_from_slice(interp.translations());
        jobs.push(Job {
            start: slot * n,
            accept: 0..n,
        });
    }
    let base = Motion::new(j, first.frame_time(), rot, pos)?;
    let mask = KnownFrames::concat(chunk.iter().map(|&i| &knowns[i]));
    let windows = ctx.run(&base, &mask, &jobs, noise, &mut |_, _| {})?;
    let mut result = Vec::with_capacity(chunk.len());
    for (&i, win) in chunk.iter().zip(&windows) {
        let mut filled = motions[i].clone();
        for f in knowns[i].generated() {
            filled.copy_frame_from(f, win, f)?;
            align_to_previous_frame(filled.rotations_mut(), j, f);
        }
        result.push(filled);
    }
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fill::options::MAX_SAMPLES;
    use crate::fill::target::Target;
    use crate::model::bundle::tests::{small_bundle_bytes, small_meta};
    use glam::{DQuat, DVec3};

    fn motion(frames: usize) -> Motion {
        window(frames, 0.0)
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
    fn fill_keeps_known_frames_and_is_deterministic() {
        for with_lstm in [false, true] {
            let inb = small(with_lstm);
            let m = motion(120);
            let known = KnownFrames::from_gaps(120, &[3..9, 40..55, 100..119]).expect("valid");
            let opts = FillOptions {
                sampler: SamplerKind::Ddim { steps: 4 },
                seed: 9,
                // 100..118 is longer than the small model's 15-frame limit.
                gaps: GapPolicy::Any,
                ..FillOptions::default()
            };
            let a = inb.fill(&Target::Model, &m, &known, &opts).expect("fills");
            check_fill(&m, &known, &a);
            let b = inb.fill(&Target::Model, &m, &known, &opts).expect("fills");
            assert_eq!(a, b, "same seed, same result");
            // Inside a one-thread pool the LSTM runs before the sampler, not beside it: the
            // same bits.
            let one = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .expect("a rayon pool")
                .install(|| inb.fill(&Target::Model, &m, &known, &opts))
                .expect("fills");
            assert_eq!(a, one, "the LSTM beside the sampler or before it");
            let c = inb
                .fill(
                    &Target::Model,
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
            gaps: GapPolicy::Any,
            ..FillOptions::default()
        };
        // Shorter than the window.
        let m = motion(20);
        let known = KnownFrames::from_gaps(20, &[5..12]).expect("valid");
        check_fill(
            &m,
            &known,
            &inb.fill(&Target::Model, &m, &known, &opts).expect("fills"),
        );
        // Only two keyframes in a long clip: gaps longer than the window.
        let m = motion(130);
        let known = KnownFrames::from_keyframes(130, &[0, 129]).expect("valid");
        check_fill(
            &m,
            &known,
            &inb.fill(&Target::Model, &m, &known, &opts).expect("fills"),
        );
        // Gaps touching both ends.
        let known = KnownFrames::from_gaps(130, &[0..4, 125..130]).expect("valid");
        check_fill(
            &m,
            &known,
            &inb.fill(&Target::Model, &m, &known, &opts).expect("fills"),
        );
        // Nothing to fill.
        let all = KnownFrames::all(130);
        assert_eq!(inb.fill(&Target::Model, &m, &all, &opts).expect("no-op"), m);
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
                check_fill(
                    &m,
                    &known,
                    &inb.fill(&Target::Model, &m, &known, &opts).expect("fills"),
                );
            }
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let inb = small(false);
        let m = motion(60);
        let opts = FillOptions::default();
        let none = KnownFrames::from_mask(vec![false; 60]);
        assert!(matches!(
            inb.fill(&Target::Model, &m, &none, &opts),
            Err(Error::Fill(_))
        ));
        let short = KnownFrames::all(59);
        assert!(matches!(
            inb.fill(&Target::Model, &m, &short, &opts),
            Err(Error::Fill(_))
        ));
        let known = KnownFrames::from_gaps(60, &[20..30]).expect("valid");
        let lstm = FillOptions {
            root: RootSource::Lstm,
            ..FillOptions::default()
        };
        assert!(matches!(
            inb.fill(&Target::Model, &m, &known, &lstm),
            Err(Error::Fill(_))
        ));
        // The small model predicts rotations, not residuals: no residual gain.
        let gain = FillOptions {
            residual_gain: 0.5,
            ..FillOptions::default()
        };
        assert!(matches!(
            inb.fill(&Target::Model, &m, &known, &gain),
            Err(Error::Config { what: "fill", .. })
        ));
        // The small model's longest gap is 15 frames: refused as trained, filled by default
        // (in pieces), and a gap at the clip's end only with GapPolicy::Any.
        let long = KnownFrames::from_gaps(60, &[20..36]).expect("valid");
        let trained = FillOptions {
            gaps: GapPolicy::Trained,
            ..opts.clone()
        };
        assert!(matches!(
            inb.fill(&Target::Model, &m, &long, &trained),
            Err(Error::GapTooLong { max_frames: 15, .. })
        ));
        let quick = FillOptions {
            sampler: SamplerKind::Ddim { steps: 2 },
            ..opts.clone()
        };
        check_fill(
            &m,
            &long,
            &inb.fill(&Target::Model, &m, &long, &quick).expect("fills"),
        );
        let end = KnownFrames::from_gaps(60, &[50..60]).expect("valid");
        for policy in [GapPolicy::Trained, GapPolicy::Long] {
            let o = FillOptions {
                gaps: policy,
                ..quick.clone()
            };
            assert!(matches!(
                inb.fill(&Target::Model, &m, &end, &o),
                Err(Error::Fill(_))
            ));
        }
        let two = Motion::new(
            2,
            1.0 / 30.0,
            vec![DQuat::IDENTITY; 4],
            vec![DVec3::ZERO; 4],
        )
        .expect("valid");
        assert!(matches!(
            inb.fill(&Target::Model, &two, &KnownFrames::all(2), &opts),
            Err(Error::SkeletonMismatch { .. })
        ));
        let mut nan = m.clone();
        nan.translations_mut()[5].x = f64::NAN;
        assert!(matches!(
            inb.fill(&Target::Model, &nan, &known, &opts),
            Err(Error::Fill(_))
        ));
        let zero_batch = FillOptions {
            max_batch: 0,
            ..FillOptions::default()
        };
        assert!(inb.fill(&Target::Model, &m, &known, &zero_batch).is_err());
        for samples in [0, MAX_SAMPLES + 1] {
            let opts = FillOptions {
                samples,
                ..FillOptions::default()
            };
            assert!(matches!(
                inb.fill(&Target::Model, &m, &known, &opts),
                Err(Error::Config { what: "fill", .. })
            ));
        }
    }

    #[test]
    fn several_samples_per_window_keep_known_frames_and_are_deterministic() {
        let inb = small(true);
        let m = motion(120);
        let known = KnownFrames::from_gaps(120, &[3..9, 40..55]).expect("valid");
        let opts = |samples| FillOptions {
            sampler: SamplerKind::Ddim { steps: 3 },
            seed: 4,
            samples,
            ..FillOptions::default()
        };
        let one = inb
            .fill(&Target::Model, &m, &known, &opts(1))
            .expect("fills");
        let three = inb
            .fill(&Target::Model, &m, &known, &opts(3))
            .expect("fills");
        check_fill(&m, &known, &three);
        assert_eq!(
            three,
            inb.fill(&Target::Model, &m, &known, &opts(3))
                .expect("fills")
        );
        assert_ne!(
            one, three,
            "the mean of three samples is not the first sample"
        );
        // The batched path of `fill_many`: one window, both ends known.
        let w = m.slice(0..50).expect("window");
        let wk = KnownFrames::from_gaps(50, &[3..9, 20..30]).expect("valid");
        let many = inb
            .fill_many(
                std::slice::from_ref(&w),
                std::slice::from_ref(&wk),
                &opts(3),
                &mut |_| {},
            )
            .expect("fills");
        check_fill(&w, &wk, &many[0]);
    }

    fn window(n: usize, phase: f64) -> Motion {
        let mut rot = Vec::new();
        let mut pos = Vec::new();
        for f in 0..n {
            let a = phase + 0.05 * f as f64;
            rot.extend([
                DQuat::from_rotation_y(a),
                DQuat::from_rotation_x(0.3 * a.sin()),
                DQuat::from_rotation_z(0.2 * a.cos()),
            ]);
            pos.extend([
                DVec3::new(10.0 * a, 90.0, 3.0 * f as f64),
                DVec3::Y,
                DVec3::Y,
            ]);
        }
        Motion::new(3, 1.0 / 30.0, rot, pos).expect("valid")
    }

    #[test]
    fn a_gap_longer_than_the_window_keeps_the_trajectory_between_its_keys() {
        // The trajectory joint walks a straight line at a steady speed. A 120-frame gap, taken
        // in pieces of the 50-frame window, is planned on that line; a 20-frame gap, in one
        // window, gets the (small, random) LSTM's trajectory, off the line.
        let inb = small(true);
        let m = window(200, 0.0);
        let known = KnownFrames::from_gaps(200, &[10..30, 50..170]).expect("valid");
        let opts = FillOptions {
            sampler: SamplerKind::Ddim { steps: 2 },
            ..FillOptions::default()
        };
        let out = inb.fill(&Target::Model, &m, &known, &opts).expect("fills");
        check_fill(&m, &known, &out);
        let traj = inb.canonical.trajectory_joint;
        let off = |f: usize| (out.translation(f, traj) - m.translation(f, traj)).length();
        for f in 50..170 {
            assert!(off(f) < 1e-6, "frame {f}: {}", off(f));
        }
        assert!(
            (10..30).any(|f| off(f) > 1e-3),
            "the LSTM ran on the short gap"
        );
    }

    #[test]
    fn fill_many_keeps_known_frames_and_fills_every_motion() {
        let inb = Inbetweener::from_bytes(small_bundle_bytes(&small_meta(true))).expect("bundle");
        let n = inb.window();
        let motions: Vec<Motion> = (0..5).map(|i| window(n, i as f64)).collect();
        let mut knowns: Vec<KnownFrames> = (0..4)
            .map(|i| KnownFrames::from_gaps(n, &[10 + i..20 + i]).expect("gap"))
            .collect();
        // One motion takes the unbatched path: its last frame is generated.
        knowns.push(KnownFrames::from_gaps(n, &[n - 5..n]).expect("gap"));
        let opts = FillOptions {
            sampler: SamplerKind::Ddim { steps: 3 },
            max_batch: 3,
            // The unbatched motion's gap runs to its last frame.
            gaps: GapPolicy::Any,
            ..FillOptions::default()
        };
        let mut calls = Vec::new();
        let out = inb
            .fill_many(&motions, &knowns, &opts, &mut |d| calls.push(d))
            .expect("fills");
        assert_eq!(out.len(), 5);
        assert_eq!(calls.last(), Some(&5));
        for ((m, k), o) in motions.iter().zip(&knowns).zip(&out) {
            for f in 0..n {
                if k.is_known(f) {
                    assert_eq!(m.frame_rotations(f), o.frame_rotations(f));
                    assert_eq!(m.frame_translations(f), o.frame_translations(f));
                } else {
                    for q in o.frame_rotations(f) {
                        assert!((q.length() - 1.0).abs() < 1e-9);
                    }
                }
            }
            assert_ne!(m, o);
        }
        // Deterministic.
        let again = inb
            .fill_many(&motions, &knowns, &opts, &mut |_| {})
            .expect("fills");
        assert_eq!(out, again);
    }

    #[test]
    fn the_model_gap_rules_are_the_library_s() {
        let inb = small(false);
        let m = motion(60);
        let opts = FillOptions {
            sampler: SamplerKind::Ddim { steps: 2 },
            gaps: GapPolicy::Trained,
            ..FillOptions::default()
        };
        assert_eq!(inb.max_gap(), 15);
        let refused = |gaps: &[Range<usize>], want: &str| {
            let known = KnownFrames::from_gaps(60, gaps).expect("valid mask");
            let e = inb
                .fill(&Target::Model, &m, &known, &opts)
                .expect_err("refused");
            assert!(e.to_string().contains(want), "{e} should mention {want}");
            let any = FillOptions {
                gaps: GapPolicy::Any,
                ..opts.clone()
            };
            check_fill(
                &m,
                &known,
                &inb.fill(&Target::Model, &m, &known, &any).expect("allowed"),
            );
        };
        refused(&[10..26], "gap 10..25 is 16 frames long");
        refused(&[0..3], "gap 0..2 touches the clip's first frame");
        refused(&[55..60], "gap 55..59 touches the clip's last frame");
        let known = KnownFrames::from_gaps(60, &[10..25]).expect("valid mask");
        check_fill(
            &m,
            &known,
            &inb.fill(&Target::Model, &m, &known, &opts)
                .expect("15 frames fit"),
        );
        let too_many = FillOptions {
            sampler: SamplerKind::Ddim { steps: 21 },
            ..opts.clone()
        };
        let e = inb
            .fill(&Target::Model, &m, &known, &too_many)
            .expect_err("schedule has 20 steps");
        assert!(e.to_string().contains("1 to 20 steps"), "{e}");
    }

    #[test]
    fn root_source_names_round_trip() {
        for r in [
            RootSource::Auto,
            RootSource::Lstm,
            RootSource::Interpolation,
        ] {
            assert_eq!(r.to_string().parse::<RootSource>().expect("parses"), r);
        }
        assert!("sideways".parse::<RootSource>().is_err());
    }
}
