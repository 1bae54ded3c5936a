//! `mib eval`: L2Q, L2P and NPSS, foot skate, floor penetration and boundary pop of the capture,
//! the baselines (and the model, raw and cleaned) on a set of clips, under the seed or the LaFAN1
//! protocol. The evaluation itself is [`mib_model::Evaluation`]; this file
//! finds and loads the clips, gets the L2P statistics and prints the table.

use crate::cli::EvalArgs;
use crate::files::{canonical, check_topology, collect_bvh, load_all, progress};
use anyhow::{Context, Result, bail};
use mib_core::window::{canonical_windows, window_starts};
use mib_core::{
    BvhClip, Physics, PosStats, PosStatsBuilder, Protocol, ResolvedCanonical, Skeleton,
};
use mib_model::export::{DEFAULT_OFFSET, DEFAULT_WINDOW};
use mib_model::{
    Character, Evaluation, HumanoidEvaluation, Inbetweener, MappedClip, Method, Target,
};
use std::path::Path;

/// Reads L2P statistics from a JSON file `{"pos_mean": [...], "pos_std": [...]}`, or from an
/// export file or a model bundle ([`mib_model::export::read_stats`]).
pub fn read_stats(path: &Path) -> Result<PosStats> {
    let bytes = std::fs::read(path).with_context(|| format!("{}", path.display()))?;
    if path.extension().is_some_and(|e| e == "json") {
        return serde_json::from_slice(&bytes)
            .with_context(|| format!("{}: not a JSON statistics file", path.display()));
    }
    mib_model::export::read_stats(&bytes).with_context(|| {
        format!(
            "{}: no L2P statistics (a JSON file, an export or a model bundle)",
            path.display()
        )
    })
}

/// L2P statistics of training clips: every window of an export's (50 frames every 20,
/// [`DEFAULT_WINDOW`], [`DEFAULT_OFFSET`]), canonicalised.
pub fn stats_from_dir(
    dir: &Path,
    skeleton: &Skeleton,
    c: &ResolvedCanonical,
) -> Result<(PosStats, usize)> {
    let paths = collect_bvh(&[dir.to_path_buf()])?;
    let pb = progress(paths.len(), "stats");
    let mut b = PosStatsBuilder::new(skeleton.len());
    let mut windows = 0;
    for p in &paths {
        let clip = BvhClip::load(p)?;
        check_topology(skeleton, &clip.skeleton, p)?;
        let starts = window_starts(clip.motion.frames(), DEFAULT_WINDOW, DEFAULT_OFFSET);
        for w in canonical_windows(&clip.skeleton, &clip.motion, &starts, DEFAULT_WINDOW, c)? {
            b.add_window(&clip.skeleton, &w)?;
            windows += 1;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok((b.finish(), windows))
}

/// Runs `mib eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    let protocol = Protocol::new(args.protocol, args.gaps.as_deref())?;
    let methods = &args.methods;
    if methods.is_empty() {
        bail!("--methods is empty");
    }
    if args.every == 0 {
        bail!("--every must be at least 1");
    }
    let paths = collect_bvh(&args.inputs)?;
    let clips = load_all(&paths, "load")?;
    let skeleton = clips[0].skeleton.clone();
    // The model on clips of another skeleton is evaluated on their own skeleton and rate; the
    // baselines alone keep the frame-based protocol on any skeleton.
    let foreign_model =
        methods.contains(&Method::Model) && clips.iter().any(|c| !own_skeleton(&c.skeleton));
    if args.seconds.is_some() || foreign_model {
        return run_humanoid(&args, &clips, &paths);
    }
    let resolved = canonical(
        &skeleton,
        args.trajectory_joint.as_deref(),
        args.forward_axis,
        protocol.facing_frame,
    )?
    .resolve(&skeleton, &clips[0].motion)?;
    let model = if methods.contains(&Method::Model)
        || (args.stats.is_none() && args.stats_from.is_none())
    {
        Some(crate::model::load(args.model.model.as_deref())?)
    } else {
        None
    };
    let (stats, stats_source) = l2p_stats(&args, &skeleton, &resolved, model.as_ref())?;
    let windows = eval_windows(&args, &protocol, &clips, &paths, &skeleton, &resolved)?;
    let opts = crate::model::options(&args.model);
    let model = model.filter(|_| methods.contains(&Method::Model));
    if let Some((m, name)) = &model {
        m.check_skeleton(&skeleton)
            .map_err(|e| anyhow::anyhow!("the clips: {e}"))?;
        eprintln!(
            "model {name}: {} {} steps, seed {}, backend {} ({} kernels)",
            opts.sampler.name(),
            m.sampler_steps(opts.sampler),
            opts.seed,
            opts.backend,
            opts.kernels
        );
    }
    let eval = Evaluation {
        protocol: &protocol,
        skeleton: &skeleton,
        stats: &stats,
        model: model.as_ref().map(|(m, _)| (m, &opts)),
        ground: model
            .as_ref()
            .map(|(m, _)| m.ground(&Target::Model))
            .unwrap_or_default(),
    };
    let pb = progress(eval.work(methods, windows.len()), "eval");
    let results = eval.run(&windows, methods, &mut |done| pb.set_position(done as u64))?;
    pb.finish_and_clear();
    outln!(
        "protocol {} · {} windows from {} clips · L2P statistics: {}",
        protocol.kind,
        windows.len(),
        clips.len(),
        stats_source
    )?;
    print_table(&results)?;
    if let Some(out) = &args.json {
        let doc = serde_json::json!({
            "protocol": protocol.kind,
            "windows": windows.len(),
            "results": results,
        });
        mib_core::write_atomic(out, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    Ok(())
}

/// The L2P statistics `mib eval` normalises by, and where they came from: `--stats`,
/// `--stats-from`, or the model bundle's own; for `skeleton`'s joints.
fn l2p_stats(
    args: &EvalArgs,
    skeleton: &Skeleton,
    resolved: &ResolvedCanonical,
    model: Option<&(Inbetweener, String)>,
) -> Result<(PosStats, String)> {
    let (stats, stats_source) = match (&args.stats, &args.stats_from, model) {
        (Some(p), _, _) => (read_stats(p)?, p.display().to_string()),
        (None, Some(dir), _) => {
            let (s, n) = stats_from_dir(dir, skeleton, resolved)?;
            (
                s,
                format!(
                    "{} ({n} windows of {DEFAULT_WINDOW}/{DEFAULT_OFFSET})",
                    dir.display()
                ),
            )
        }
        (None, None, Some((m, name))) => {
            // The model bundle's statistics (its training split), as the model was trained.
            let st = m.meta().stats.clone().with_context(|| {
                format!("model {name} carries no L2P statistics: pass --stats FILE or --stats-from TRAIN_DIR")
            })?;
            (st, format!("model {name} (its training split)"))
        }
        (None, None, None) => {
            bail!("no L2P statistics: pass --stats FILE or --stats-from TRAIN_DIR")
        }
    };
    if stats.std.len() != skeleton.len() * 3 || stats.mean.len() != skeleton.len() * 3 {
        bail!(
            "the L2P statistics ({stats_source}) are for {} joints, these clips have {}: pass --stats FILE or --stats-from TRAIN_DIR",
            stats.std.len() / 3,
            skeleton.len()
        );
    }
    Ok((stats, stats_source))
}

/// The canonicalised windows of `clips` under `protocol`, every `--every`th, at most `--limit`.
fn eval_windows(
    args: &EvalArgs,
    protocol: &Protocol,
    clips: &[BvhClip],
    paths: &[std::path::PathBuf],
    skeleton: &Skeleton,
    resolved: &ResolvedCanonical,
) -> Result<Vec<mib_core::Motion>> {
    let mut windows = Vec::new();
    for (clip, path) in clips.iter().zip(paths) {
        check_topology(skeleton, &clip.skeleton, path)?;
        let starts = protocol.window_starts(clip.motion.frames());
        windows.extend(canonical_windows(
            skeleton,
            &clip.motion,
            &starts,
            protocol.window,
            resolved,
        )?);
    }
    if args.every > 1 {
        windows = windows.into_iter().step_by(args.every).collect();
    }
    if let Some(limit) = args.limit {
        windows.truncate(limit);
    }
    if windows.is_empty() {
        bail!(
            "no clip is long enough for a {}-frame window",
            protocol.window
        );
    }
    Ok(windows)
}

/// The results as a table, one row per method and gap.
fn print_table(results: &[mib_model::EvalResult]) -> Result<()> {
    outln!(
        "{:<18} {:>4} {:>9} {:>9} {:>9} {:>9} {PHYSICS_HEADER}",
        "method",
        "gap",
        "L2Q",
        "L2P",
        "NPSS",
        "MPJPE"
    )?;
    for r in results {
        outln!(
            "{:<18} {:>4} {:>9.5} {:>9.5} {:>9.5} {:>9.3} {}",
            r.method,
            r.gap,
            r.metrics.l2q,
            r.metrics.l2p,
            r.metrics.npss,
            r.metrics.mpjpe,
            physics_cells(r.physics.as_ref())
        )?;
    }
    Ok(())
}

/// One clip's results of the humanoid evaluation as a table, one row per method and gap.
fn print_humanoid_table(results: &[mib_model::HumanoidResult]) -> Result<()> {
    outln!(
        "{:<18} {:>6} {:>7} {:>9} {:>9} {:>9} {PHYSICS_HEADER}",
        "method",
        "gap s",
        "windows",
        "L2Q",
        "L2P",
        "MPJPE/h"
    )?;
    for r in results {
        outln!(
            "{:<18} {:>6.2} {:>7} {:>9.5} {:>9.5} {:>9.5} {}",
            r.method,
            r.gap_seconds,
            r.windows,
            r.l2q,
            r.l2p,
            r.mpjpe,
            physics_cells(Some(&r.physics))
        )?;
    }
    Ok(())
}

/// Column titles of [`physics_cells`].
const PHYSICS_HEADER: &str = "skate cm/s  skating  below cm  below>1cm  pop ×cap";

/// The physical measures of one row (blank for a skeleton that is not a humanoid).
fn physics_cells(p: Option<&Physics>) -> String {
    match p {
        Some(p) => format!(
            "{:>10.1} {:>8.3} {:>9.3} {:>10.3} {:>9.2}",
            p.foot_skate, p.skating_frames, p.penetration, p.penetrating_frames, p.boundary_pop
        ),
        None => String::new(),
    }
}

/// Whether a skeleton is the default model's own (the Bandai-Namco one).
fn own_skeleton(s: &Skeleton) -> bool {
    Inbetweener::default_model().is_ok_and(|m| m.is_model_skeleton(s))
}

/// `mib eval` on clips of any humanoid skeleton, each at its own frame rate
/// ([`HumanoidEvaluation`]); one table per clip.
fn run_humanoid(args: &EvalArgs, clips: &[BvhClip], paths: &[std::path::PathBuf]) -> Result<()> {
    let gaps = args.seconds.clone().unwrap_or_else(|| vec![0.5, 1.0]);
    if gaps.iter().any(|g| !(g.is_finite() && *g > 0.0)) {
        bail!("--seconds: gaps must be positive numbers of seconds");
    }
    let methods = &args.methods;
    let opts = crate::model::options(&args.model);
    let model = if methods.contains(&Method::Model) {
        Some(crate::model::load(args.model.model.as_deref())?)
    } else {
        None
    };
    let mut docs = Vec::new();
    // Clips that cannot be mapped onto the humanoid roles are reported on one line each and
    // left out; the others are still evaluated.
    let mut refused = Vec::new();
    for (clip, path) in clips.iter().zip(paths) {
        let known = mib_core::KnownFrames::all(clip.motion.frames());
        // Up and units of this clip, as the model sees them (the default model without one).
        let mapped = crate::model::humanoid_map(clip, &known, &args.map).and_then(|map| {
            let character = Character::with_map(&clip.skeleton, map.clone(), &clip.motion, &known)?;
            Ok((map, Target::from(character)))
        });
        let (map, target) = match mapped {
            Ok(m) => m,
            Err(e) => {
                let chain: Vec<String> = e.chain().map(ToString::to_string).collect();
                eprintln!("{}: refused: {}", path.display(), chain.join(": "));
                refused.push(path.display().to_string());
                continue;
            }
        };
        let ground = match &model {
            Some((m, _)) => m.ground(&target),
            None => Inbetweener::default_model()?.ground(&target),
        };
        let eval = HumanoidEvaluation {
            ground,
            gain_check: args.model.checks_gain(true),
            ..HumanoidEvaluation::default()
        };
        let pb = progress(1, "eval");
        let mapped = MappedClip {
            skeleton: &clip.skeleton,
            motion: &clip.motion,
            map: &map,
        };
        let results = match eval.run(
            mapped,
            &gaps,
            methods,
            model.as_ref().map(|(m, _)| (m, &opts)),
            &mut |done, total| {
                pb.set_length(total as u64);
                pb.set_position(done as u64);
            },
        ) {
            Ok(r) => r,
            Err(e @ (mib_model::Error::Fill(_) | mib_model::Error::GapTooLong { .. })) => {
                pb.finish_and_clear();
                outln!("{}: skipped: {e}", path.display())?;
                continue;
            }
            Err(e) => return Err(e).with_context(|| path.display().to_string()),
        };
        pb.finish_and_clear();
        outln!(
            "{} · {} joints at {:.4} fps · windows of {} frames",
            path.display(),
            clip.skeleton.len(),
            1.0 / clip.motion.frame_time(),
            (eval.window / clip.motion.frame_time()).round()
        )?;
        print_humanoid_table(&results)?;
        docs.push(serde_json::json!({
            "clip": path.display().to_string(),
            "fps": 1.0 / clip.motion.frame_time(),
            "results": results,
        }));
    }
    if let Some(out) = &args.json {
        let doc = serde_json::json!({ "protocol": "humanoid", "clips": docs, "refused": refused });
        mib_core::write_atomic(out, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    if !refused.is_empty() {
        bail!(
            "{} of {} clips refused (each named above); the others were evaluated",
            refused.len(),
            clips.len()
        );
    }
    Ok(())
}
