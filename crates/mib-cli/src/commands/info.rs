//! `mib info`: what a BVH file contains.

use crate::cli::{HumanoidArgs, InfoArgs};
use anyhow::Result;
use mib_core::HumanoidMap;
use mib_core::window::detect_trajectory_joint;
use mib_core::{BvhClip, forward_kinematics};
use mib_model::{GapLimit, Inbetweener};
use serde_json::json;
use std::path::Path;

/// The humanoid map of a clip (with the `--joint-map` overrides, not yet validated) and the
/// default model's gap limit at its rate.
struct Humanoid {
    map: HumanoidMap,
    limit: GapLimit,
}

fn humanoid(clip: &BvhClip, args: &HumanoidArgs) -> Result<Humanoid> {
    let map = crate::model::detected_map(clip, 0, args)?;
    let model = Inbetweener::default_model()?;
    Ok(Humanoid {
        map,
        limit: model.gap_limit(clip.motion.frame_time()),
    })
}

/// Runs `mib info`.
pub fn run(args: InfoArgs) -> Result<()> {
    let mut docs = Vec::new();
    for path in &args.files {
        let clip = BvhClip::load(path)?;
        let info = ClipInfo::new(path, &clip)?;
        if args.json {
            docs.push(info.json(&args)?);
        } else {
            info.print(&args)?;
        }
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&docs)?)?;
    }
    Ok(())
}

/// One clip as `mib info` describes it.
struct ClipInfo<'a> {
    path: &'a Path,
    clip: &'a BvhClip,
    /// The detected trajectory joint.
    traj: usize,
    /// The corners of the box the trajectory joint stays in.
    lo: glam::DVec3,
    hi: glam::DVec3,
}

impl<'a> ClipInfo<'a> {
    fn new(path: &'a Path, clip: &'a BvhClip) -> Result<Self> {
        let (s, m) = (&clip.skeleton, &clip.motion);
        let traj = detect_trajectory_joint(m);
        let g = forward_kinematics(s, m)?;
        let (mut lo, mut hi) = (
            glam::DVec3::splat(f64::INFINITY),
            glam::DVec3::splat(f64::NEG_INFINITY),
        );
        for f in 0..g.frames() {
            let p = g.positions()[f * s.len() + traj];
            lo = lo.min(p);
            hi = hi.max(p);
        }
        Ok(ClipInfo {
            path,
            clip,
            traj,
            lo,
            hi,
        })
    }

    /// The clip as one JSON object (`--json`).
    fn json(&self, args: &InfoArgs) -> Result<serde_json::Value> {
        let (path, clip, traj, lo, hi) = (self.path, self.clip, self.traj, self.lo, self.hi);
        let (s, m) = (&clip.skeleton, &clip.motion);
        let fps = 1.0 / m.frame_time();
        let joints: Vec<_> = (0..s.len())
            .map(|j| {
                json!({
                    "name": s.names()[j],
                    "parent": s.parents()[j],
                    "offset": s.offsets()[j].to_array(),
                    "channels": s.channels()[j].iter().map(|c| c.as_str()).collect::<Vec<_>>(),
                })
            })
            .collect();
        let humanoid = if args.humanoid {
            let h = humanoid(clip, &args.map)?;
            json!({
                "map": h.map.to_overrides(),
                "missing": h.map.missing().iter().map(|r| r.name()).collect::<Vec<_>>(),
                "gap_limit": {"seconds": h.limit.seconds, "frames": h.limit.frames},
            })
        } else {
            serde_json::Value::Null
        };
        Ok(json!({
            "humanoid": humanoid,
            "path": path.display().to_string(),
            "joints": joints,
            "frames": m.frames(),
            "frame_time": m.frame_time(),
            "fps": fps,
            "channel_count": s.channel_count(),
            "trajectory_joint": s.names()[traj],
            "trajectory_extent": {"min": lo.to_array(), "max": hi.to_array(), "size": (hi - lo).to_array()},
        }))
    }

    /// The clip for a person.
    fn print(&self, args: &InfoArgs) -> Result<()> {
        let (path, clip, traj, lo, hi) = (self.path, self.clip, self.traj, self.lo, self.hi);
        let (s, m) = (&clip.skeleton, &clip.motion);
        let fps = 1.0 / m.frame_time();
        outln!("{}", path.display())?;
        outln!(
            "  joints:   {} (root {}, trajectory {})",
            s.len(),
            s.names()[0],
            s.names()[traj]
        )?;
        outln!(
            "  frames:   {} at {:.2} fps ({:.2} s, frame time {})",
            m.frames(),
            fps,
            m.frames() as f64 * m.frame_time(),
            m.frame_time()
        )?;
        // Group joints by channel layout.
        let mut layouts: Vec<(Vec<&str>, usize)> = Vec::new();
        for ch in s.channels() {
            let names: Vec<&str> = ch.iter().map(|c| c.as_str()).collect();
            match layouts.iter_mut().find(|(l, _)| *l == names) {
                Some((_, n)) => *n += 1,
                None => layouts.push((names, 1)),
            }
        }
        outln!("  channels: {} per frame", s.channel_count())?;
        for (names, n) in layouts {
            let desc = if names.is_empty() {
                "(none)".to_string()
            } else {
                names.join(" ")
            };
            outln!("            {n} joint(s) × {}: {desc}", names.len())?;
        }
        let size = hi - lo;
        outln!(
            "  trajectory extent ({}): x {:.2}..{:.2}, y {:.2}..{:.2}, z {:.2}..{:.2} (size {:.2} × {:.2} × {:.2})",
            s.names()[traj],
            lo.x,
            hi.x,
            lo.y,
            hi.y,
            lo.z,
            hi.z,
            size.x,
            size.y,
            size.z
        )?;
        if args.humanoid {
            let h = humanoid(clip, &args.map)?;
            outln!("  humanoid map (role, joint, how it was found):")?;
            out!("{}", h.map)?;
            match h.map.validate() {
                Ok(()) => outln!(
                    "  gaps:     the default model was trained for gaps of up to {:.3} s between \
                     known frames, {} frames at this rate (longer ones are filled in pieces)",
                    h.limit.seconds,
                    h.limit.frames
                )?,
                Err(e) => outln!("  not fillable: {e} (--joint-map FILE names the joints)")?,
            }
        }
        Ok(())
    }
}
