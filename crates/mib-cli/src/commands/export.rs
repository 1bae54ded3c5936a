//! `mib export`: BVH clips to training tensors (docs/FORMATS.md §1).

use crate::cli::ExportArgs;
use crate::files::{canonical, check_topology, collect_bvh, progress};
use anyhow::{Context, Result, bail};
use mib_core::rotation::quat_to_ortho6d;
use mib_core::window::{canonical_windows, window_starts};
use mib_core::{BvhClip, PosStatsBuilder, ResolvedCanonical, write_atomic};
use safetensors::{Dtype, tensor::TensorView};
use serde_json::json;
use std::collections::HashMap;
use std::time::Instant;

fn bytes_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn bytes_i64(v: &[i64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn bytes_f64(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Runs `mib export`.
pub fn run(args: ExportArgs) -> Result<()> {
    let start = Instant::now();
    if args.output.exists() && !args.force {
        bail!(
            "{}: already exists (use --force to overwrite)",
            args.output.display()
        );
    }
    if args.window == 0 || args.offset == 0 {
        bail!("--window and --offset must be positive");
    }
    if args.facing_frame >= args.window {
        bail!(
            "--facing-frame {} is outside the {}-frame window",
            args.facing_frame,
            args.window
        );
    }
    let paths = collect_bvh(&args.inputs)?;
    let root = common_root(&paths);
    let pb = progress(paths.len(), "export");
    let mut q: Vec<f32> = Vec::new();
    let mut x: Vec<f32> = Vec::new();
    let mut win_clip: Vec<i64> = Vec::new();
    let mut win_start: Vec<i64> = Vec::new();
    let mut clips_meta: Vec<String> = Vec::new();
    let mut skipped = Vec::new();
    let mut first: Option<(mib_core::Skeleton, ResolvedCanonical, f64)> = None;
    let mut stats: Option<PosStatsBuilder> = None;
    let mut traj_disagreements = 0usize;
    for path in &paths {
        let clip = BvhClip::load(path)?;
        let rel = path
            .strip_prefix(&root)
            .unwrap_or(path)
            .display()
            .to_string();
        if first.is_none() {
            let c = canonical(
                &clip.skeleton,
                args.trajectory_joint.as_deref(),
                args.forward_axis,
                args.facing_frame,
            )?;
            let resolved = c.resolve(&clip.skeleton, &clip.motion)?;
            stats = Some(PosStatsBuilder::new(clip.skeleton.len()));
            first = Some((clip.skeleton.clone(), resolved, clip.motion.frame_time()));
        }
        let Some((skeleton, resolved, _)) = first.as_ref() else {
            unreachable!("set above")
        };
        check_topology(skeleton, &clip.skeleton, path)?;
        if args.trajectory_joint.is_none()
            && mib_core::window::detect_trajectory_joint(&clip.motion) != resolved.trajectory_joint
        {
            traj_disagreements += 1;
        }
        let starts = window_starts(clip.motion.frames(), args.window, args.offset);
        if starts.is_empty() {
            skipped.push(json!({"path": rel, "frames": clip.motion.frames(),
                "reason": format!("too short for a {}-frame window (needs at least {} frames)", args.window, args.window + 1)}));
            pb.inc(1);
            continue;
        }
        let windows =
            canonical_windows(&clip.skeleton, &clip.motion, &starts, args.window, resolved)
                .with_context(|| path.display().to_string())?;
        let clip_index = clips_meta.len() as i64;
        clips_meta.push(rel);
        for (w, s) in windows.iter().zip(&starts) {
            if let Some(st) = stats.as_mut() {
                st.add_window(&clip.skeleton, w);
            }
            for (r, t) in w.rotations().iter().zip(w.translations()) {
                q.extend(quat_to_ortho6d(*r).map(|v| v as f32));
                x.extend(t.to_array().map(|v| v as f32));
            }
            win_clip.push(clip_index);
            win_start.push(*s as i64);
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let (Some((skeleton, resolved, frame_time)), Some(stats)) = (first, stats) else {
        bail!("no clips to export");
    };
    let n_windows = win_clip.len();
    if n_windows == 0 {
        bail!(
            "every clip is shorter than the {}-frame window; nothing to export",
            args.window
        );
    }
    let stats = stats.finish();
    let j = skeleton.len();
    let meta = json!({
        "format_version": 1,
        "window": args.window,
        "offset": args.offset,
        "facing_frame": resolved.facing_frame,
        "trajectory_joint": resolved.trajectory_joint,
        "forward_axis": resolved.forward_axis.to_array(),
        "frame_time": frame_time,
        "skeleton": {
            "names": skeleton.names(),
            "parents": skeleton.parents_i64(),
            "offsets": skeleton.offsets().iter().map(|o| o.to_array()).collect::<Vec<_>>(),
        },
        "clips": clips_meta,
        "skipped": skipped,
        "ortho6d": "columns01",
    });
    let (qb, xb) = (bytes_f32(&q), bytes_f32(&x));
    let (cb, sb) = (bytes_i64(&win_clip), bytes_i64(&win_start));
    let (mb, db) = (bytes_f64(&stats.mean), bytes_f64(&stats.std));
    let n = args.window;
    let tensors = vec![
        (
            "Q",
            TensorView::new(Dtype::F32, vec![n_windows, n, j, 6], &qb)?,
        ),
        (
            "X",
            TensorView::new(Dtype::F32, vec![n_windows, n, j, 3], &xb)?,
        ),
        (
            "window_clip",
            TensorView::new(Dtype::I64, vec![n_windows], &cb)?,
        ),
        (
            "window_start",
            TensorView::new(Dtype::I64, vec![n_windows], &sb)?,
        ),
        ("pos_mean", TensorView::new(Dtype::F64, vec![j * 3], &mb)?),
        ("pos_std", TensorView::new(Dtype::F64, vec![j * 3], &db)?),
    ];
    let mut md = HashMap::new();
    md.insert("mib_export".to_string(), meta.to_string());
    let bytes = safetensors::serialize(tensors, Some(md))?;
    write_atomic(&args.output, &bytes)?;
    let n_skipped = meta["skipped"].as_array().map_or(0, Vec::len);
    eprintln!(
        "exported {n_windows} windows of {n} frames from {} clips to {} ({:.1} MB) in {:.1} s",
        paths.len() - n_skipped,
        args.output.display(),
        bytes.len() as f64 / 1e6,
        start.elapsed().as_secs_f64()
    );
    eprintln!(
        "trajectory joint: {} · forward axis {:?} · facing frame {}",
        skeleton.names()[resolved.trajectory_joint],
        resolved.forward_axis.to_array(),
        resolved.facing_frame
    );
    if n_skipped > 0 {
        eprintln!("skipped {n_skipped} clip(s) too short for one window:");
        for s in meta["skipped"].as_array().into_iter().flatten() {
            eprintln!(
                "  {} ({} frames)",
                s["path"].as_str().unwrap_or("?"),
                s["frames"]
            );
        }
    }
    if traj_disagreements > 0 {
        eprintln!(
            "note: in {traj_disagreements} clip(s) another joint would be detected as the trajectory joint; \
             every clip used {} (the first clip's)",
            skeleton.names()[resolved.trajectory_joint]
        );
    }
    Ok(())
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
