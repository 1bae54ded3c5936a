//! `mib export`: BVH clips to training tensors (docs/FORMATS.md §1), with
//! [`mib_model::TrainingExport`]; this file finds the clips and reports.

use crate::cli::{ExportArgs, HumanoidArgs};
use crate::files::{canonical, collect_bvh, progress};
use anyhow::{Context, Result, bail};
use mib_core::{BvhClip, KnownFrames, Motion, write_atomic};
use mib_model::{ExportSettings, ExportSummary, Inbetweener, Target, TrainingExport};
use std::time::Instant;

/// Runs `mib export`.
pub fn run(args: ExportArgs) -> Result<()> {
    let start = Instant::now();
    if args.output.exists() && !args.force {
        bail!(
            "{}: already exists (use --force to overwrite)",
            args.output.display()
        );
    }
    let paths = collect_bvh(&args.inputs)?;
    let root = common_root(&paths);
    // Joint names and axes on the command line refer to the first clip's skeleton.
    let Some(first_path) = paths.first() else {
        bail!("no clips to export");
    };
    if args.map.joint_map.is_some() && !args.retarget {
        bail!("--joint-map needs --retarget (without it clips are exported on their own skeleton)");
    }
    let target = match args.retarget {
        true => Some(crate::model::load(args.model.as_deref())?),
        false => None,
    };
    let first = BvhClip::load(first_path)?;
    let canonical = match &target {
        Some((model, name)) => {
            if args.trajectory_joint.is_some() || args.forward_axis.is_some() {
                bail!(
                    "--retarget uses the model's trajectory joint and forward axis: drop --trajectory-joint / --forward-axis"
                );
            }
            let c = model.meta().canonical.as_ref().with_context(|| {
                format!("model {name} carries no canonicalisation to export for")
            })?;
            mib_core::Canonical {
                trajectory_joint: Some(c.trajectory_joint),
                forward_axis: Some(c.forward_axis),
                facing_frame: args.facing_frame,
            }
        }
        None => canonical(
            &first.skeleton,
            args.trajectory_joint.as_deref(),
            args.forward_axis,
            args.facing_frame,
        )?,
    };
    let mut next = Some(first);
    let mut export = TrainingExport::new(ExportSettings {
        window: args.window,
        offset: args.offset,
        canonical,
        pad_short: args.pad_short,
    })?;
    let pb = progress(paths.len(), "export");
    for path in &paths {
        let clip = match next.take() {
            Some(c) => c,
            None => BvhClip::load(path)?,
        };
        let rel = path
            .strip_prefix(&root)
            .unwrap_or(path)
            .display()
            .to_string();
        match &target {
            Some((model, _)) => {
                let motion = retargeted(model, &clip, &args.map)
                    .with_context(|| path.display().to_string())?;
                export.add_motion(&rel, model.skeleton(), &motion)
            }
            None => export.add_clip(&rel, &clip),
        }
        .with_context(|| path.display().to_string())?;
        pb.inc(1);
    }
    pb.finish_and_clear();
    let summary = export.finish()?;
    write_atomic(&args.output, &summary.bytes)?;
    eprintln!(
        "exported {} windows of {} frames from {} clips to {} ({:.1} MB) in {:.1} s",
        summary.windows,
        args.window,
        summary.clips,
        args.output.display(),
        summary.bytes.len() as f64 / 1e6,
        start.elapsed().as_secs_f64()
    );
    report(&summary);
    Ok(())
}

/// What the export did, on stderr: the trajectory joint and axis, and the clips padded, skipped
/// or in disagreement about the trajectory joint.
fn report(summary: &ExportSummary) {
    let names = summary.skeleton.names();
    eprintln!(
        "trajectory joint: {} · forward axis {:?} · facing frame {}",
        names[summary.canonical.trajectory_joint],
        summary.canonical.forward_axis.to_array(),
        summary.canonical.facing_frame
    );
    if summary.padded > 0 {
        eprintln!(
            "padded {} clip(s) shorter than one window by holding their first and last frames",
            summary.padded
        );
    }
    if !summary.skipped.is_empty() {
        eprintln!(
            "skipped {} clip(s) too short for one window:",
            summary.skipped.len()
        );
        for s in &summary.skipped {
            eprintln!("  {} ({} frames)", s.path, s.frames);
        }
    }
    if summary.trajectory_disagreements > 0 {
        eprintln!(
            "note: in {} clip(s) another joint would be detected as the trajectory joint; \
             every clip used {} (the first clip's)",
            summary.trajectory_disagreements, names[summary.canonical.trajectory_joint]
        );
    }
}

/// `clip` on `model`'s skeleton at the model's rate; a clip on the model's own skeleton at its
/// rate as it is.
fn retargeted(model: &Inbetweener, clip: &BvhClip, map: &HumanoidArgs) -> Result<Motion> {
    let known = KnownFrames::all(clip.motion.frames());
    match crate::model::target(model, clip, &known, map)? {
        Target::Character(character) => Ok(model.retarget_motion(&character, &clip.motion)?),
        Target::Model => Ok(clip.motion.clone()),
    }
}

/// The longest common directory of the paths (clip paths in the metadata are relative to it).
fn common_root(paths: &[std::path::PathBuf]) -> std::path::PathBuf {
    let Some(first) = paths.first() else {
        return Default::default();
    };
    let mut root = first.parent().map(|p| p.to_path_buf()).unwrap_or_default();
    for p in paths {
        while !p.starts_with(&root) {
            if !root.pop() {
                return Default::default();
            }
        }
    }
    root
}
