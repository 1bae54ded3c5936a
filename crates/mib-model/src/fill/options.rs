//! The options of one fill ([`FillOptions`]) and their rules, checked once
//! ([`FillOptions::validate`]) for every way a fill runs: on the model's skeleton, through a
//! [`Character`](crate::Character), in a transition.

use mib_core::FeetCleanup;

use crate::backend::Backend;
use crate::error::{Error, Result};
use crate::fast::kernels::Kernels;
use crate::model::bundle::BundleMeta;
use crate::sampling::sampler::SamplerKind;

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

mib_core::named_enum! {
    RootSource, "root source", Error, |message| Error::Config { what: "root source", message };
    Auto => "auto",
    Lstm => "lstm",
    Interpolation => "interp" | "interpolation",
}

/// Which gaps a fill accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[non_exhaustive]
pub enum GapPolicy {
    /// What the model was trained for: every gap at most [`Inbetweener::max_gap`](crate::Inbetweener::max_gap) frames long,
    /// with a known frame before and after it (the clip's first and last frames kept).
    Trained,
    /// Gaps of any length with a known frame before and after them (the clip's first and last
    /// frames kept). A gap longer than the model's is generated in overlapping pieces of its
    /// window, the trajectory planned over the whole gap between its keys first; with the
    /// default model this beats interpolation at 45, 60 and 90 frames on L2Q, L2P, NPSS and
    /// world-space joint error (MODEL_CARD.md, "Long gaps").
    #[default]
    Long,
    /// Any gap: [`GapPolicy::Long`], and gaps at the clip's ends extrapolated from one side
    /// (outside what the model was trained for; quality unmeasured).
    Any,
}

/// The rule of [`GapPolicy::Trained`] and [`GapPolicy::Long`]: no gap touches the clip's first
/// or last frame.
pub(crate) fn check_gap_ends(gaps: &[mib_core::FrameRange], frames: usize) -> Result<()> {
    for g in gaps {
        if g.first == 0 {
            return Err(Error::Fill(format!(
                "gap {g} touches the clip's first frame; frame 0 must be kept"
            )));
        }
        if g.last + 1 == frames {
            return Err(Error::Fill(format!(
                "gap {g} touches the clip's last frame; frame {} must be kept",
                frames - 1
            )));
        }
    }
    Ok(())
}

/// The most samples per window [`FillOptions::samples`] accepts.
pub const MAX_SAMPLES: usize = 64;

/// Share of the clean-up's boundary rotation offsets (stage 1, `FeetCleanup::rotation_scale`)
/// kept for a model trained on the Hermite base, whose rotations already carry the keys'
/// angular velocity, on a rig of the model's proportions. Chosen on the val split with
/// `models/mib-v3c` (MODEL_CARD.md, "Sixth session"): at 1, cleaned L2Q at gap 5 was 11 % above
/// the raw output's; at 0.5 it is 3 % above, with L2P halved and the pop at most 1.25× the
/// capture's. On retargeted rigs the whole shares did better on every clip family.
pub const HERMITE_ROTATION_SCALE: f64 = 0.5;

/// Options of one fill.
#[derive(Debug, Clone, PartialEq)]
pub struct FillOptions {
    /// Sampler and number of steps (default DDIM, [`crate::DEFAULT_DDIM_STEPS`] = 5 steps).
    pub sampler: SamplerKind,
    /// Seed of the sampler's noise; the same seed gives the same result bit for bit.
    pub seed: u64,
    /// Source of the trajectory joint's translation.
    pub root: RootSource,
    /// burn backend to run on.
    pub backend: Backend,
    /// Implementation of the networks' layers (default: mib's fused CPU kernels).
    pub kernels: Kernels,
    /// Most windows denoised together in one batch (at least 1).
    pub max_batch: usize,
    /// Which gaps are accepted (default: those the model was trained for).
    pub gaps: GapPolicy,
    /// How far the generated rotations depart from the model's base (interpolation, or the
    /// Hermite base of a model trained with `base: hermite`), as a share of what the network
    /// predicts (default 1: the model as trained; 0: the base). Below 1 it guides every
    /// denoising step toward the residual of zero — less motion than the
    /// model would add where the context does not call for it. Residual models only
    /// (`residual: true` in the bundle, as the default model), 0 to 1.
    pub residual_gain: f32,
    /// Samples drawn for every window, each from its own noise, and averaged into one fill
    /// (default 1; at most [`MAX_SAMPLES`]). The mean of several samples is nearer the
    /// conditional mean the L2 metrics reward, and where the samples disagree it lies between
    /// them; the network runs on `samples` times as many windows (MODEL_CARD.md, "Fourth
    /// session: several samples per window"). With 1 the fill is exactly the single sample's.
    pub samples: usize,
    /// Clean-up of the generated frames after sampling (default: [`FeetCleanup::default`]);
    /// `None` gives the model's raw output. It runs on humanoid skeletons (the model's own, or a
    /// [`crate::Character`]'s) and leaves other skeletons as sampled.
    pub cleanup: Option<FeetCleanup>,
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
            gaps: GapPolicy::default(),
            residual_gain: 1.0,
            samples: 1,
            cleanup: Some(FeetCleanup::default()),
        }
    }
}

impl FillOptions {
    /// Checks the options against the model `meta` describes: `max_batch ≥ 1`, an LSTM if
    /// [`RootSource::Lstm`], DDIM steps within the model's schedule, a residual gain in 0..=1
    /// (other than 1 only for a residual model), and 1 to [`MAX_SAMPLES`] samples per window.
    /// [`Inbetweener::check`](crate::Inbetweener::check) runs it first, on either target.
    pub fn validate(&self, meta: &BundleMeta) -> Result<()> {
        if self.max_batch == 0 {
            return Err(Error::Fill("max_batch must be at least 1".into()));
        }
        if self.root == RootSource::Lstm && meta.lstm.is_none() {
            return Err(Error::Fill(
                "root source \"lstm\" requested, but the bundle has no position LSTM".into(),
            ));
        }
        let total = meta.schedule.steps;
        if let SamplerKind::Ddim { steps } = self.sampler
            && (steps == 0 || steps > total)
        {
            return Err(Error::Config {
                what: "sampler",
                message: format!(
                    "DDIM needs 1 to {total} steps (the model's schedule), got {steps}"
                ),
            });
        }
        if !(0.0..=1.0).contains(&self.residual_gain) {
            return Err(Error::Config {
                what: "fill",
                message: format!(
                    "residual gain must be between 0 and 1, got {}",
                    self.residual_gain
                ),
            });
        }
        if self.residual_gain != 1.0 && !meta.unet.residual {
            return Err(Error::Config {
                what: "fill",
                message: "a residual gain other than 1 needs a residual model (the bundle's UNet \
                          predicts rotations, not their difference from interpolation)"
                    .into(),
            });
        }
        if !(1..=MAX_SAMPLES).contains(&self.samples) {
            return Err(Error::Config {
                what: "fill",
                message: format!(
                    "samples per window must be between 1 and {MAX_SAMPLES}, got {}",
                    self.samples
                ),
            });
        }
        Ok(())
    }
}
