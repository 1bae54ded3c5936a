//! Filling a frame range from the viewer: the available methods, and a job that runs the fill
//! on a background thread, reports progress, and hands back the filled motion.
//!
//! The baselines come from mib-core; [`FillMethod::Model`] runs a learned
//! [`mib_model::Inbetweener`] with the sampler settings of a [`ModelFill`] and reports its
//! sampler steps as they finish.

use crate::error::{Error, Result};
use mib_core::{FrameRange, KnownFrames, ModelProvenance, Motion, Skeleton, baseline};
use mib_model::{FillOptions, Inbetweener, Progress, SamplerKind, Target};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::sync::{Arc, Mutex};

/// How missing frames are generated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FillMethod {
    /// The learned model (diffusion UNet for rotations, LSTM or interpolation for the root).
    Model,
    /// Translation LERP and local-rotation SLERP between the frames around each gap.
    Interpolation,
    /// Interpolation whose rotations carry the keys' angular velocity on
    /// (`mib_core::baseline::hermite`).
    Hermite,
    /// Each gap holds the last known frame before it.
    ZeroVelocity,
}

// The names used in the UI, on the command line and in the mask sidecar's `method` field; `mib
// eval`'s short names are aliases.
mib_core::named_enum! {
    FillMethod, "method", Error, Error::InvalidArgument;
    Model => "model",
    Interpolation => "interpolation" | "interp",
    Hermite => "hermite",
    ZeroVelocity => "zero-velocity" | "zerovel",
}

/// How the viewer filled a clip: the `method` and model fields of the mask sidecar it saves
/// (`mib_core::MaskSidecar`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FillProvenance {
    /// [`FillMethod::name`] of the method.
    pub method: String,
    /// For the model: its sampler settings and which model.
    pub model: Option<ModelProvenance>,
}

/// A loaded model and how to sample it: what [`FillMethod::Model`] needs.
#[derive(Debug, Clone)]
pub struct ModelFill {
    /// The model, shared with the window (loading it takes a moment, so it is loaded once).
    pub model: Arc<Inbetweener>,
    /// Name for the sidecar's `model` field: `"default"` or the bundle's file name.
    pub name: String,
    /// Sampler and number of steps.
    pub sampler: SamplerKind,
    /// Seed of the sampler's noise.
    pub seed: u64,
}

impl ModelFill {
    /// The fill options of these settings (everything else the library's defaults, so the
    /// viewer follows the same rules as `mib fill` and an engine).
    pub fn options(&self) -> FillOptions {
        FillOptions {
            sampler: self.sampler,
            seed: self.seed,
            ..FillOptions::default()
        }
    }

    /// The sidecar's informative fields for a fill with these settings (DDPM runs every step of
    /// the model's schedule).
    pub fn provenance(&self) -> ModelProvenance {
        ModelProvenance {
            sampler: self.sampler.name().into(),
            steps: self.model.sampler_steps(self.sampler),
            seed: self.seed,
            model: self.name.clone(),
        }
    }
}

/// One fill to run: the method and, for [`FillMethod::Model`], the model and its settings.
#[derive(Debug, Clone)]
pub struct FillRequest {
    /// The method.
    pub method: FillMethod,
    /// The model; required by [`FillMethod::Model`], ignored by the baselines.
    pub model: Option<ModelFill>,
}

impl FillRequest {
    /// A baseline fill (no model).
    pub fn baseline(method: FillMethod) -> FillRequest {
        FillRequest {
            method,
            model: None,
        }
    }

    /// Checks that the request can fill `motion` (a clip with `skeleton`) with the mask
    /// `known` before any work starts: for the model, that it is loaded, that it can reach the
    /// clip (`mib_model::Inbetweener::target`: its own skeleton at its rate, or a humanoid it
    /// retargets) and that it accepts the gaps there (`mib_model::Inbetweener::check`). Returns
    /// the model's fill target; `None` for a baseline.
    pub fn check(
        &self,
        skeleton: &Skeleton,
        motion: &Motion,
        known: &KnownFrames,
    ) -> Result<Option<Target>> {
        if self.method != FillMethod::Model {
            return Ok(None);
        }
        let m = self.model.as_ref().ok_or_else(|| {
            Error::InvalidArgument(
                "no model is loaded (the embedded default failed to load; try --model PATH)".into(),
            )
        })?;
        let target = m.model.target(skeleton, motion, known)?;
        m.model.check(&target, motion, known, &m.options())?;
        Ok(Some(target))
    }

    /// Fills the unknown frames of `motion` (a clip with `skeleton`), reporting progress.
    pub fn run(
        &self,
        skeleton: &Skeleton,
        motion: &Motion,
        known: &KnownFrames,
        progress: &mut dyn FnMut(JobProgress),
    ) -> Result<Motion> {
        progress(JobProgress::default());
        let target = self.check(skeleton, motion, known)?;
        let out = match (self.method, &self.model) {
            (FillMethod::Interpolation, _) => baseline::interpolate(motion, known)?,
            (FillMethod::ZeroVelocity, _) => baseline::zero_velocity(motion, known)?,
            (FillMethod::Hermite, _) => baseline::hermite(motion, known)?,
            (FillMethod::Model, Some(m)) => {
                let target = target.ok_or_else(|| {
                    Error::InvalidArgument("the model's fill target was not found".into())
                })?;
                let opts = m.options();
                let mut report = |p: Progress| {
                    progress(JobProgress {
                        fraction: if p.steps == 0 {
                            0.0
                        } else {
                            p.step as f32 / p.steps as f32
                        },
                        model: Some(p),
                    })
                };
                m.model
                    .fill_with_progress(&target, motion, known, &opts, &mut report)?
            }
            // `check` returned an error above.
            (FillMethod::Model, None) => {
                return Err(Error::InvalidArgument("no model is loaded".into()));
            }
        };
        progress(JobProgress {
            fraction: 1.0,
            model: None,
        });
        Ok(out)
    }
}

/// Where a running fill is.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct JobProgress {
    /// Progress of the current piece of work in 0..=1 (for the model: the current batch).
    pub fraction: f32,
    /// The model's last report (batches done, step of the current batch).
    pub model: Option<Progress>,
}

impl JobProgress {
    /// A short description for the progress bar, e.g. `batch 1 · step 12/50`.
    pub fn describe(&self) -> Option<String> {
        self.model.map(|p| {
            format!(
                "batch {} · step {}/{}",
                // Reports come during a batch; it counts as done only after its last step.
                p.batches_done + 1,
                p.step,
                p.steps
            )
        })
    }
}

/// The mask for filling `range` of a clip whose generated frames are already `known`'s unknown
/// ones: the frames to fill (input to the method) and the result's mask (old ∪ new generated).
pub fn fill_masks(
    known: &KnownFrames,
    range: std::ops::Range<usize>,
) -> Result<(KnownFrames, KnownFrames)> {
    let frames = known.len();
    let Some(shown) = FrameRange::from_range(range.clone()) else {
        return Err(Error::InvalidArgument("the fill range is empty".into()));
    };
    if range.start == 0 || range.end >= frames {
        return Err(Error::InvalidArgument(format!(
            "fill range {shown} must leave a kept frame before and after it (the clip has \
             {frames} frames)"
        )));
    }
    let input = KnownFrames::from_gaps(frames, std::slice::from_ref(&range))?;
    let result = KnownFrames::from_mask(
        (0..frames)
            .map(|f| known.is_known(f) && !range.contains(&f))
            .collect(),
    );
    Ok((input, result))
}

/// A fill running on a background thread.
pub struct FillJob {
    progress: Arc<Mutex<JobProgress>>,
    result: Receiver<Result<Motion>>,
    /// What is being filled, for the UI.
    pub label: String,
}

impl FillJob {
    /// Starts `request` on a copy of the inputs; `wake` is called on progress and when done (the
    /// window uses it to request a repaint).
    pub fn spawn(
        request: FillRequest,
        skeleton: Skeleton,
        motion: Motion,
        known: KnownFrames,
        label: String,
        wake: impl Fn() + Send + 'static,
    ) -> Result<FillJob> {
        let progress = Arc::new(Mutex::new(JobProgress::default()));
        let (tx, rx) = std::sync::mpsc::channel();
        let p = Arc::clone(&progress);
        std::thread::Builder::new()
            .name("mib-view fill".into())
            .spawn(move || {
                let mut report = |mut x: JobProgress| {
                    x.fraction = x.fraction.clamp(0.0, 1.0);
                    // A poisoned lock only means a reader panicked; the value is still plain data.
                    *p.lock().unwrap_or_else(|e| e.into_inner()) = x;
                    wake();
                };
                let out = request.run(&skeleton, &motion, &known, &mut report);
                // The window may have been closed; then nobody wants the result.
                let _ = tx.send(out);
                wake();
            })
            .map_err(|e| Error::InvalidArgument(format!("cannot start the fill thread: {e}")))?;
        Ok(FillJob {
            progress,
            result: rx,
            label,
        })
    }

    /// The latest progress report.
    pub fn progress(&self) -> JobProgress {
        *self.progress.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The result once the job has finished.
    pub fn try_take(&self) -> Option<Result<Motion>> {
        match self.result.try_recv() {
            Ok(r) => Some(r),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => Some(Err(Error::InvalidArgument(
                "the fill thread stopped".into(),
            ))),
        }
    }

    /// Waits for the result (tests and scripts; the window polls [`FillJob::try_take`]).
    pub fn wait(&self) -> Result<Motion> {
        self.result
            .recv()
            .unwrap_or_else(|_| Err(Error::InvalidArgument("the fill thread stopped".into())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture;

    #[test]
    fn background_interpolation_fills_the_range() {
        let (skeleton, motion) = fixture::walker(20, false).expect("fixture");
        let known = KnownFrames::all(20);
        assert!(fill_masks(&known, 0..3).is_err());
        assert!(fill_masks(&known, 15..20).is_err());
        let (input, result) = fill_masks(&known, 5..9).expect("valid range");
        assert_eq!(result.gaps(), vec![5..9]);
        let job = FillJob::spawn(
            FillRequest::baseline(FillMethod::Interpolation),
            skeleton,
            motion.clone(),
            input,
            "t".into(),
            || {},
        )
        .expect("thread");
        let out = loop {
            if let Some(r) = job.try_take() {
                break r.expect("fills");
            }
            std::thread::yield_now();
        };
        assert_eq!(job.progress().fraction, 1.0);
        assert_eq!(out.frames(), 20);
        assert_eq!(out.frame_rotations(4), motion.frame_rotations(4));
        // Hips translation is interpolated linearly inside the gap.
        let mid = out.translation(7, 0);
        let want = motion
            .translation(4, 0)
            .lerp(motion.translation(9, 0), 3.0 / 5.0);
        assert!(mid.abs_diff_eq(want, 1e-9), "{mid} vs {want}");
    }

    #[test]
    fn the_hermite_baseline_fills_as_mib_core_does_and_parses_by_name() {
        let (skeleton, motion) = fixture::walker(20, false).expect("fixture");
        let (input, _) = fill_masks(&KnownFrames::all(20), 5..9).expect("valid range");
        let job = FillJob::spawn(
            FillRequest::baseline(FillMethod::Hermite),
            skeleton,
            motion.clone(),
            input.clone(),
            "t".into(),
            || {},
        )
        .expect("thread");
        let out = job.wait().expect("fills");
        assert_eq!(out, baseline::hermite(&motion, &input).expect("hermite"));
        let names: Vec<&str> = FillMethod::ALL.iter().map(|m| m.name()).collect();
        assert!(names.contains(&"hermite"));
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "{names:?}");
        for m in FillMethod::ALL {
            assert_eq!(m.name().parse::<FillMethod>().expect("parses"), m);
        }
        // `mib eval`'s short names work here too.
        assert_eq!(
            "interp".parse::<FillMethod>().expect("alias"),
            FillMethod::Interpolation
        );
        assert!("spline".parse::<FillMethod>().is_err());
    }

    fn default_model(sampler: SamplerKind) -> ModelFill {
        ModelFill {
            model: Arc::new(Inbetweener::default_model().expect("the embedded model loads")),
            name: "default".into(),
            sampler,
            seed: 3,
        }
    }

    #[test]
    fn model_without_a_model_or_on_another_skeleton_is_an_error() {
        let (skeleton, motion) = fixture::walker(20, true).expect("fixture");
        let (input, _) = fill_masks(&KnownFrames::all(20), 5..9).expect("valid range");
        let none = FillRequest::baseline(FillMethod::Model);
        assert!(none.check(&skeleton, &motion, &input).is_err());
        let request = FillRequest {
            method: FillMethod::Model,
            model: Some(default_model(SamplerKind::Ddim { steps: 2 })),
        };
        let job =
            FillJob::spawn(request, skeleton, motion, input, "t".into(), || {}).expect("thread");
        let err = job
            .wait()
            .expect_err("the walker is not a humanoid the model can fill");
        assert!(err.to_string().contains("not a humanoid"), "{err}");
        assert!(err.is_bad_input());
    }

    #[test]
    fn the_model_fills_a_clip_on_another_skeleton() {
        // MocapBank: arms-down rest pose, Perfume-style names, no toes.
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../mib-core/tests/data/test_mocapbank.bvh"
        );
        let clip = mib_core::BvhClip::load(path.as_ref()).expect("the fixture loads");
        let frames = clip.motion.frames();
        let request = FillRequest {
            method: FillMethod::Model,
            model: Some(default_model(SamplerKind::Ddim { steps: 2 })),
        };
        let (input, _) = fill_masks(&KnownFrames::all(frames), 100..120).expect("valid range");
        let character = request
            .check(&clip.skeleton, &clip.motion, &input)
            .expect("a humanoid the model fills");
        assert!(character.is_some(), "another skeleton is retargeted");
        let out = request
            .run(&clip.skeleton, &clip.motion, &input, &mut |_| {})
            .expect("fills");
        for f in 0..frames {
            let same = out.frame_rotations(f) == clip.motion.frame_rotations(f);
            assert_eq!(same, input.is_known(f), "frame {f}");
        }
    }

    #[test]
    fn the_viewer_accepts_what_mib_fill_accepts() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../mib-cli/assets/sample.bvh");
        let clip = mib_core::BvhClip::load(path.as_ref()).expect("the sample clip loads");
        let frames = clip.motion.frames();
        let request = FillRequest {
            method: FillMethod::Model,
            model: Some(default_model(SamplerKind::Ddim { steps: 2 })),
        };
        // A 40-frame gap is longer than the default model's 30: filled in pieces, as mib fill
        // does by default.
        let (input, _) = fill_masks(&KnownFrames::all(frames), 20..60).expect("valid range");
        request
            .check(&clip.skeleton, &clip.motion, &input)
            .expect("a long gap is accepted");
        // A gap at the clip's end is refused (the range already is).
        assert!(fill_masks(&KnownFrames::all(frames), 20..frames).is_err());
    }

    #[test]
    fn model_fills_the_sample_clip_and_keeps_known_frames() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../mib-cli/assets/sample.bvh");
        let clip = mib_core::BvhClip::load(path.as_ref()).expect("the sample clip loads");
        let frames = clip.motion.frames();
        let (input, result) = fill_masks(&KnownFrames::all(frames), 50..65).expect("valid range");
        let fill = default_model(SamplerKind::Ddim { steps: 5 });
        assert_eq!(fill.provenance().sampler, "ddim");
        assert_eq!(fill.provenance().steps, 5);
        let request = FillRequest {
            method: FillMethod::Model,
            model: Some(fill),
        };
        let job = FillJob::spawn(
            request,
            clip.skeleton.clone(),
            clip.motion.clone(),
            input,
            "t".into(),
            || {},
        )
        .expect("thread");
        let out = job.wait().expect("the model fills the gap");
        assert_eq!(job.progress().fraction, 1.0);
        assert_eq!(out.frames(), frames);
        for f in (0..frames).filter(|&f| result.is_known(f)) {
            assert_eq!(
                out.frame_rotations(f),
                clip.motion.frame_rotations(f),
                "frame {f}"
            );
            for j in 0..out.joints() {
                assert_eq!(
                    out.translation(f, j),
                    clip.motion.translation(f, j),
                    "frame {f}"
                );
            }
        }
        // Generated frames are new, unit-quaternion poses.
        let changed = (50..65).any(|f| out.frame_rotations(f) != clip.motion.frame_rotations(f));
        assert!(changed, "the gap was not filled");
        for f in 50..65 {
            for q in out.frame_rotations(f) {
                assert!((q.length() - 1.0).abs() < 1e-6, "frame {f}: {q}");
            }
        }
    }
}
