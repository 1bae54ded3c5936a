//! The model named on the command line (or the embedded default) and the fill options of the
//! shared model arguments.

use crate::cli::{HumanoidArgs, ModelArgs};
use anyhow::{Context, Result};
use mib_core::{BvhClip, FeetCleanup, HumanoidMap, KnownFrames};
use mib_model::{FillOptions, GapPolicy, Inbetweener, Target};
use std::path::Path;

/// The model named on the command line, or the embedded default, with its display name.
pub fn load(path: Option<&Path>) -> Result<(Inbetweener, String)> {
    match path {
        None => Ok((
            Inbetweener::default_model().context("the embedded default model")?,
            "default".to_string(),
        )),
        Some(p) => {
            let bytes =
                std::fs::read(p).with_context(|| format!("model bundle {}", p.display()))?;
            let m = Inbetweener::from_bytes(bytes)
                .with_context(|| format!("model bundle {}", p.display()))?;
            Ok((m, p.display().to_string()))
        }
    }
}

/// The fill options the model arguments ask for (the model checks them when it fills).
pub fn options(args: &ModelArgs) -> FillOptions {
    FillOptions {
        sampler: match args.steps {
            Some(steps) => args.sampler.with_steps(steps),
            None => args.sampler,
        },
        seed: args.seed,
        root: args.root,
        backend: args.backend,
        kernels: args.kernels,
        gaps: if args.any_gap {
            GapPolicy::Any
        } else {
            GapPolicy::Long
        },
        residual_gain: args
            .residual_gain
            .unwrap_or(FillOptions::default().residual_gain),
        samples: args.samples,
        cleanup: match args.cleanup {
            crate::cli::Cleanup::Feet => Some(FeetCleanup::default()),
            crate::cli::Cleanup::None => None,
        },
        ..FillOptions::default()
    }
}

/// The humanoid map of a clip, detected on frame `reference` and overridden by the
/// `--joint-map` file if one is given; not yet validated (for `mib info`, which shows a partial
/// map).
pub fn detected_map(clip: &BvhClip, reference: usize, args: &HumanoidArgs) -> Result<HumanoidMap> {
    let mut map = HumanoidMap::detect_partial(&clip.skeleton, Some((&clip.motion, reference)))?;
    if let Some(path) = &args.joint_map {
        let context = || format!("joint map {}", path.display());
        let text = std::fs::read_to_string(path).with_context(context)?;
        let overrides = HumanoidMap::parse_overrides(&text).with_context(context)?;
        map.apply_overrides(&clip.skeleton, &overrides)
            .with_context(context)?;
    }
    Ok(map)
}

/// What `mib info --humanoid` and `--joint-map` can do about a clip whose humanoid is not found.
const MAP_HINT: &str =
    "`mib info --humanoid` shows what was found; --joint-map FILE names the joints";

/// The humanoid map of a clip: detected (judged on the first kept frame), then overridden by
/// the `--joint-map` file if one is given, and checked.
pub fn humanoid_map(
    clip: &BvhClip,
    known: &KnownFrames,
    args: &HumanoidArgs,
) -> Result<HumanoidMap> {
    let first = (0..known.len()).find(|&f| known.is_known(f)).unwrap_or(0);
    let map = detected_map(clip, first, args)?;
    map.validate()
        .map_err(|e| anyhow::anyhow!("{e} ({MAP_HINT})"))?;
    Ok(map)
}

/// The clip's fill target: the model's choice ([`Inbetweener::target`]: its own skeleton at its
/// rate directly, any other clip through its detected humanoid), or with `--joint-map` a
/// character with the edited map.
pub fn target(
    model: &Inbetweener,
    clip: &BvhClip,
    known: &KnownFrames,
    args: &HumanoidArgs,
) -> Result<Target> {
    if args.joint_map.is_none() {
        return model
            .target(&clip.skeleton, &clip.motion, known)
            .map_err(|e| match e {
                mib_model::Error::Core(mib_core::Error::Humanoid(_)) => {
                    anyhow::anyhow!("{e} ({MAP_HINT})")
                }
                e => e.into(),
            });
    }
    let map = humanoid_map(clip, known, args)?;
    Ok(model.target_with_map(&clip.skeleton, map, &clip.motion, known)?)
}
