//! `mib calibrate`: measures a model bundle's humanoid calibration on clips of its skeleton and
//! writes the bundle with it (tensors unchanged).

use crate::cli::CalibrateArgs;
use crate::{files, model};
use anyhow::{Context, Result, bail};
use mib_core::write_atomic;
use mib_model::character::measure_model_calibration;

/// Runs `mib calibrate`.
pub fn run(args: CalibrateArgs) -> Result<()> {
    if args.output.exists() && !args.force {
        bail!(
            "{}: already exists (use --force to overwrite)",
            args.output.display()
        );
    }
    let (inb, name) = model::load(args.model.as_deref())?;
    let bytes: Vec<u8> = match &args.model {
        Some(p) => std::fs::read(p).with_context(|| format!("model bundle {}", p.display()))?,
        None => mib_model::default_model::bytes().to_vec(),
    };
    let paths = files::collect_bvh(&args.inputs)?;
    let clips = files::load_all(&paths, "loading")?;
    for (clip, path) in clips.iter().zip(&paths) {
        files::check_topology(inb.skeleton(), &clip.skeleton, path)?;
    }
    let calibration = measure_model_calibration(inb.skeleton(), clips.iter().map(|c| &c.motion))?;
    let mut meta = inb.meta().clone();
    meta.humanoid = Some(calibration);
    let out = meta.rewrite_bundle(&bytes)?;
    write_atomic(&args.output, &out)?;
    let frames: usize = clips.iter().map(|c| c.motion.frames()).sum();
    outln!(
        "calibrated {name} on {} clips ({frames} frames); wrote {}",
        clips.len(),
        args.output.display()
    )?;
    Ok(())
}
