//! `mib eval`: L2Q, L2P and NPSS of the baselines (and the model) on a set of clips, under the
//! seed or the LaFAN1 protocol.

use crate::cli::EvalArgs;
use crate::files::{canonical, check_topology, collect_bvh, load_all, progress};
use anyhow::{Context, Result, bail};
use mib_core::metrics::evaluated_frames;
use mib_core::window::{canonical_windows, window_starts};
use mib_core::{
    BvhClip, MetricsAccumulator, Motion, PosStats, PosStatsBuilder, Protocol, ProtocolKind,
    ResolvedCanonical, Skeleton, baseline,
};
use serde_json::json;
use std::path::Path;

/// A method under evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Method {
    Interp,
    ZeroVel,
    Model,
}

impl Method {
    fn parse(s: &str) -> Result<Self> {
        match s.trim() {
            "interp" | "interpolation" => Ok(Method::Interp),
            "zerovel" | "zero-velocity" => Ok(Method::ZeroVel),
            "model" => Ok(Method::Model),
            other => bail!("unknown method '{other}' (interp, zerovel, model)"),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Method::Interp => "interp",
            Method::ZeroVel => "zerovel",
            Method::Model => "model",
        }
    }
}

/// Reads L2P statistics from an export file, a model bundle or a JSON file.
pub fn read_stats(path: &Path) -> Result<PosStats> {
    let bytes = std::fs::read(path).with_context(|| format!("{}", path.display()))?;
    if path.extension().is_some_and(|e| e == "json") {
        let v: serde_json::Value = serde_json::from_slice(&bytes)
            .with_context(|| format!("{}: not JSON", path.display()))?;
        return stats_from_json(&v).with_context(|| format!("{}", path.display()));
    }
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .with_context(|| format!("{}: not a JSON or .safetensors file", path.display()))?;
    if let (Ok(m), Ok(s)) = (st.tensor("pos_mean"), st.tensor("pos_std")) {
        let f64s = |t: safetensors::tensor::TensorView<'_>| -> Result<Vec<f64>> {
            if t.dtype() != safetensors::Dtype::F64 {
                bail!("{}: pos_mean/pos_std must be F64", path.display());
            }
            Ok(t.data()
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
                .collect())
        };
        return Ok(PosStats {
            mean: f64s(m)?,
            std: f64s(s)?,
        });
    }
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)?;
    let meta = header
        .metadata()
        .as_ref()
        .and_then(|m| m.get("mib_bundle"))
        .with_context(|| {
            format!(
                "{}: neither pos_mean/pos_std tensors nor mib_bundle metadata",
                path.display()
            )
        })?;
    let v: serde_json::Value = serde_json::from_str(meta)?;
    stats_from_json(&v["stats"]).with_context(|| format!("{}: bundle statistics", path.display()))
}

fn stats_from_json(v: &serde_json::Value) -> Result<PosStats> {
    let arr = |k: &str| -> Result<Vec<f64>> {
        v[k].as_array()
            .with_context(|| format!("missing '{k}'"))?
            .iter()
            .map(|x| {
                x.as_f64()
                    .with_context(|| format!("'{k}' holds a non-number"))
            })
            .collect()
    };
    Ok(PosStats {
        mean: arr("pos_mean")?,
        std: arr("pos_std")?,
    })
}

/// L2P statistics of training clips: every 50-frame window every 20 frames, canonicalised.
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
        let starts = window_starts(clip.motion.frames(), 50, 20);
        for w in canonical_windows(&clip.skeleton, &clip.motion, &starts, 50, c)? {
            b.add_window(&clip.skeleton, &w);
            windows += 1;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok((b.finish(), windows))
}

/// Runs `mib eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    let kind: ProtocolKind = args.protocol.parse()?;
    let protocol = Protocol::new(kind, args.gaps.as_deref())?;
    let methods: Vec<Method> = args
        .methods
        .iter()
        .map(|m| Method::parse(m))
        .collect::<Result<_>>()?;
    if methods.is_empty() {
        bail!("--methods is empty");
    }
    let paths = collect_bvh(&args.inputs)?;
    let clips = load_all(&paths, "load")?;
    let skeleton = clips[0].skeleton.clone();
    let resolved = canonical(
        &skeleton,
        args.trajectory_joint.as_deref(),
        args.forward_axis,
        protocol.facing_frame,
    )?
    .resolve(&skeleton, &clips[0].motion)?;
    let (stats, stats_source) = match (&args.stats, &args.stats_from) {
        (Some(p), _) => (read_stats(p)?, p.display().to_string()),
        (None, Some(dir)) => {
            let (s, n) = stats_from_dir(dir, &skeleton, &resolved)?;
            (s, format!("{} ({n} windows of 50/20)", dir.display()))
        }
        (None, None) => {
            // The model bundle's statistics (its training split), as the model was trained.
            let (m, name) = crate::model::load(args.model.as_deref())?;
            let st = m.meta().stats.as_ref().with_context(|| {
                format!("model {name} carries no L2P statistics: pass --stats FILE or --stats-from TRAIN_DIR")
            })?;
            if st.pos_std.len() != skeleton.len() * 3 {
                bail!(
                    "the L2P statistics of model {name} are for {} joints, these clips have {}: pass --stats FILE or --stats-from TRAIN_DIR",
                    st.pos_std.len() / 3,
                    skeleton.len()
                );
            }
            (
                PosStats {
                    mean: st.pos_mean.clone(),
                    std: st.pos_std.clone(),
                },
                format!("model {name} (its training split)"),
            )
        }
    };
    if stats.std.len() != skeleton.len() * 3 {
        bail!(
            "L2P statistics have {} dimensions; this skeleton needs {}",
            stats.std.len(),
            skeleton.len() * 3
        );
    }
    let mut windows = Vec::new();
    for (clip, path) in clips.iter().zip(&paths) {
        check_topology(&skeleton, &clip.skeleton, path)?;
        let starts = protocol.window_starts(clip.motion.frames());
        windows.extend(canonical_windows(
            &skeleton,
            &clip.motion,
            &starts,
            protocol.window,
            &resolved,
        )?);
    }
    if args.every == 0 {
        bail!("--every must be at least 1");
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
    let model = if methods.contains(&Method::Model) {
        let (m, name) = crate::model::load(args.model.as_deref())?;
        m.check_skeleton(&skeleton)
            .map_err(|e| anyhow::anyhow!("the clips' skeleton does not match the model ({e})"))?;
        let opts = crate::model::options(
            &args.sampler,
            args.steps,
            args.seed,
            None,
            &args.backend,
            &args.kernels,
            &m,
        )?;
        let (sampler, steps) = crate::model::sampler_name(&opts, &m);
        eprintln!(
            "model {name}: {sampler} {steps} steps, seed {}, backend {} ({} kernels)",
            args.seed,
            opts.backend.name(),
            opts.kernels.name()
        );
        Some((m, opts))
    } else {
        None
    };
    let pb = progress(protocol.cases.len() * methods.len() * windows.len(), "eval");
    let mut results = Vec::new();
    for case in &protocol.cases {
        let frames = evaluated_frames(&case.known);
        let crops: Vec<Motion> = windows
            .iter()
            .map(|w| w.slice(0..case.frames))
            .collect::<mib_core::Result<_>>()?;
        for &method in &methods {
            let preds: Vec<Motion> = match (method, &model) {
                (Method::Interp, _) => crops
                    .iter()
                    .map(|c| baseline::interpolate(c, &case.known))
                    .collect::<mib_core::Result<_>>()?,
                (Method::ZeroVel, _) => crops
                    .iter()
                    .map(|c| baseline::zero_velocity(c, &case.known))
                    .collect::<mib_core::Result<_>>()?,
                (Method::Model, Some((m, opts))) => {
                    let masks = vec![case.known.clone(); crops.len()];
                    let base = pb.position();
                    let preds = m.fill_many(&crops, &masks, opts, &mut |done| {
                        pb.set_position(base + done as u64)
                    })?;
                    pb.set_position(base);
                    preds
                }
                (Method::Model, None) => {
                    unreachable!("the model is loaded when the method is requested")
                }
            };
            let mut acc = MetricsAccumulator::new();
            for (c, p) in crops.iter().zip(&preds) {
                acc.add(&skeleton, c, p, &frames, &stats)?;
                pb.inc(1);
            }
            let m = acc.finish();
            let name = match (method, &model) {
                (Method::Model, Some((mm, opts))) => {
                    let (s, n) = crate::model::sampler_name(opts, mm);
                    format!("model-{s}{n}")
                }
                _ => method.name().to_string(),
            };
            results.push(json!({"method": name, "gap": case.gap, "l2q": m.l2q, "l2p": m.l2p, "npss": m.npss}));
        }
    }
    pb.finish_and_clear();
    println!(
        "protocol {} · {} windows from {} clips · L2P statistics: {}",
        kind.name(),
        windows.len(),
        clips.len(),
        stats_source
    );
    println!(
        "{:<10} {:>4} {:>9} {:>9} {:>9}",
        "method", "gap", "L2Q", "L2P", "NPSS"
    );
    for r in &results {
        println!(
            "{:<10} {:>4} {:>9.5} {:>9.5} {:>9.5}",
            r["method"].as_str().unwrap_or(""),
            r["gap"].as_u64().unwrap_or(0),
            r["l2q"].as_f64().unwrap_or(f64::NAN),
            r["l2p"].as_f64().unwrap_or(f64::NAN),
            r["npss"].as_f64().unwrap_or(f64::NAN)
        );
    }
    if let Some(out) = &args.json {
        let doc = json!({"protocol": kind.name(), "windows": windows.len(), "results": results});
        mib_core::write_atomic(out, serde_json::to_string_pretty(&doc)?.as_bytes())?;
    }
    Ok(())
}
