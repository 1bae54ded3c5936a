//! Filling a frame range from the viewer: the available methods, and a job that runs the fill
//! on a background thread, reports progress, and hands back the filled motion.
//!
//! The methods are mib-core's baselines. A learned model plugs in as another [`FillMethod`]
//! variant whose `run` calls `mib_model::Inbetweener::fill` and reports its sampler progress.

use crate::error::{Error, Result};
use mib_core::{KnownFrames, Motion, baseline};
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError};

/// How missing frames are generated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FillMethod {
    /// Translation LERP and local-rotation SLERP between the frames around each gap.
    Interpolation,
    /// Each gap holds the last known frame before it.
    ZeroVelocity,
}

impl FillMethod {
    /// Every method this build offers.
    pub const ALL: [FillMethod; 2] = [FillMethod::Interpolation, FillMethod::ZeroVelocity];

    /// The name used in the UI and the mask sidecar's `method` field.
    pub fn name(self) -> &'static str {
        match self {
            FillMethod::Interpolation => "interpolation",
            FillMethod::ZeroVelocity => "zero-velocity",
        }
    }

    /// Fills the unknown frames of `motion`; `progress` receives values in 0..=1.
    pub fn run(
        self,
        motion: &Motion,
        known: &KnownFrames,
        progress: &dyn Fn(f32),
    ) -> Result<Motion> {
        progress(0.0);
        let out = match self {
            FillMethod::Interpolation => baseline::interpolate(motion, known)?,
            FillMethod::ZeroVelocity => baseline::zero_velocity(motion, known)?,
        };
        progress(1.0);
        Ok(out)
    }
}

/// The mask for filling `range` of a clip whose generated frames are already `known`'s unknown
/// ones: the frames to fill (input to the method) and the result's mask (old ∪ new generated).
pub fn fill_masks(
    known: &KnownFrames,
    range: std::ops::Range<usize>,
) -> Result<(KnownFrames, KnownFrames)> {
    let frames = known.len();
    if range.start == 0 || range.end >= frames || range.start >= range.end {
        return Err(Error::InvalidArgument(format!(
            "fill range {}..{} must leave a kept frame before and after it (clip has {frames} frames)",
            range.start, range.end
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
    progress: Arc<AtomicU32>,
    result: Receiver<Result<Motion>>,
    /// What is being filled, for the UI.
    pub label: String,
}

impl FillJob {
    /// Starts `method` on a copy of the inputs; `wake` is called on progress and when done (the
    /// window uses it to request a repaint).
    pub fn spawn(
        method: FillMethod,
        motion: Motion,
        known: KnownFrames,
        label: String,
        wake: impl Fn() + Send + 'static,
    ) -> Result<FillJob> {
        let progress = Arc::new(AtomicU32::new(0));
        let (tx, rx) = std::sync::mpsc::channel();
        let p = Arc::clone(&progress);
        std::thread::Builder::new()
            .name("mib-view fill".into())
            .spawn(move || {
                let report = |x: f32| {
                    p.store(x.clamp(0.0, 1.0).to_bits(), Ordering::Relaxed);
                    wake();
                };
                let out = method.run(&motion, &known, &report);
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

    /// Progress in 0..=1.
    pub fn progress(&self) -> f32 {
        f32::from_bits(self.progress.load(Ordering::Relaxed))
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture;

    #[test]
    fn background_interpolation_fills_the_range() {
        let (_, motion) = fixture::walker(20, false).expect("fixture");
        let known = KnownFrames::all(20);
        assert!(fill_masks(&known, 0..3).is_err());
        assert!(fill_masks(&known, 15..20).is_err());
        let (input, result) = fill_masks(&known, 5..9).expect("valid range");
        assert_eq!(result.gaps(), vec![5..9]);
        let job = FillJob::spawn(
            FillMethod::Interpolation,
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
        assert_eq!(job.progress(), 1.0);
        assert_eq!(out.frames(), 20);
        assert_eq!(out.frame_rotations(4), motion.frame_rotations(4));
        // Hips translation is interpolated linearly inside the gap.
        let mid = out.translation(7, 0);
        let want = motion
            .translation(4, 0)
            .lerp(motion.translation(9, 0), 3.0 / 5.0);
        assert!(mid.abs_diff_eq(want, 1e-9), "{mid} vs {want}");
    }
}
