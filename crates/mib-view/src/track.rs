//! A loaded motion as the viewer sees it: skeleton, local motion, which frames were generated,
//! and what drawing needs precomputed once (global poses, the bones to draw, the trajectory
//! joint, bounds, size); plus the per-frame position error against a reference clip.

use crate::error::{Error, Result};
use glam::{DQuat, DVec3, Vec3};
use mib_core::sidecar::sidecar_path;
use mib_core::{
    BvhClip, ChannelData, GlobalPoses, KnownFrames, MaskSidecar, Motion, Skeleton,
    forward_kinematics,
};
use std::path::{Path, PathBuf};

/// Body height of the default model's skeleton (file units: centimetres), once per process.
fn model_body_height() -> Option<f64> {
    static HEIGHT: std::sync::OnceLock<Option<f64>> = std::sync::OnceLock::new();
    *HEIGHT.get_or_init(|| {
        let model = mib_model::Inbetweener::default_model().ok()?;
        let map = mib_core::HumanoidMap::detect(model.skeleton(), None).ok()?;
        mib_core::retarget::body_height(model.skeleton(), &map)
    })
}

/// The feet contacts of a humanoid clip whose world `upright` turns Y-up, heights along the
/// clip's own up and lengths scaled by its body height against the model skeleton's, as `mib
/// eval` measures them; `None` for other skeletons.
fn foot_contacts(
    skeleton: &Skeleton,
    map: &mib_core::HumanoidMap,
    motion: &Motion,
    upright: DQuat,
) -> Option<mib_core::Contacts> {
    let height = mib_core::retarget::body_height(skeleton, map)?;
    let up = upright.inverse() * DVec3::Y;
    let ground = mib_core::Ground::new(up, height / model_body_height()?).ok()?;
    mib_core::cleanup::detect_contacts(
        skeleton,
        map,
        &ground,
        motion,
        &mib_core::FeetCleanup::default(),
    )
    .ok()
}

/// One bone to draw: from a joint to a child joint or to an End Site.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BoneEnd {
    /// Ends at this joint (whose parent is the bone's start).
    Joint(usize),
    /// Ends at the start joint's End Site, at this local offset.
    EndSite(DVec3),
}

/// A bone: starts at joint `from`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bone {
    /// Start joint.
    pub from: usize,
    /// End.
    pub to: BoneEnd,
}

/// An axis-aligned box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Smallest corner.
    pub min: Vec3,
    /// Largest corner.
    pub max: Vec3,
}

impl Bounds {
    /// The empty box (adding any point makes it that point).
    pub const EMPTY: Bounds = Bounds {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };

    /// Grows the box to contain `p`.
    pub fn add(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }

    /// The smallest box containing both.
    pub fn union(self, other: Bounds) -> Bounds {
        Bounds {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
        }
    }

    /// The box moved by `d`.
    pub fn translated(self, d: Vec3) -> Bounds {
        Bounds {
            min: self.min + d,
            max: self.max + d,
        }
    }

    /// Whether the box contains at least one point.
    pub fn is_valid(&self) -> bool {
        self.min.cmple(self.max).all()
    }

    /// Centre of the box.
    pub fn center(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }
}

/// A motion loaded into the viewer.
#[derive(Debug, Clone)]
pub struct Track {
    /// Display name (the file name).
    pub name: String,
    /// Where it was loaded from, if from a file.
    pub path: Option<PathBuf>,
    /// The skeleton.
    pub skeleton: Skeleton,
    /// Local poses.
    pub motion: Motion,
    /// The file's channel values, kept so that saving reproduces untouched channels.
    pub source: Option<ChannelData>,
    /// Kept (known) versus generated frames.
    pub known: KnownFrames,
    /// Global poses of every frame, turned Y-up where the clip's world is not
    /// (`mib_core::retarget::world_up`).
    pub poses: GlobalPoses,
    /// The bones to draw.
    pub bones: Vec<Bone>,
    /// Joints drawn as spheres: the body, i.e. every joint but the bookkeeping ones.
    pub drawn_joints: Vec<usize>,
    /// Bookkeeping joints above the body (a static root far from the hips, …), top-down, as
    /// decided by [`crate::body::bookkeeping_joints`]: no bone is drawn from them, they are at
    /// most marked on the floor, and they are left out of [`Track::bounds`] and [`Track::size`].
    pub bookkeeping: Vec<usize>,
    /// The joint whose path is the root trajectory.
    pub trajectory_joint: usize,
    /// Box around every drawn (body) joint and End Site over all frames.
    pub bounds: Bounds,
    /// Lowest point reached (the floor height).
    pub floor: f32,
    /// Character size: the largest extent of the first frame's pose.
    pub size: f32,
    /// How the viewer filled this clip, for the sidecar it saves (`None`: loaded from a file).
    pub fill: Option<crate::fill::FillProvenance>,
    /// Feet in contact with the floor at each frame (`mib_core::cleanup::detect_contacts`);
    /// `None` for a skeleton that is not a humanoid.
    pub contacts: Option<mib_core::Contacts>,
}

impl Track {
    /// Loads a BVH file and, when `mask` is `None`, the sidecar `FILE.mask.json` if it exists.
    pub fn load(path: &Path, mask_path: Option<&Path>) -> Result<Track> {
        let clip = BvhClip::load(path)?;
        let frames = clip.motion.frames();
        let known = match mask_path {
            Some(m) => MaskSidecar::read(m)?.known(frames, m)?,
            None => {
                let side = sidecar_path(path);
                if side.is_file() {
                    MaskSidecar::read(&side)?.known(frames, &side)?
                } else {
                    KnownFrames::all(frames)
                }
            }
        };
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let mut t = Track::new(name, clip.skeleton, clip.motion, known)?;
        t.path = Some(path.to_path_buf());
        t.source = Some(clip.source);
        Ok(t)
    }

    /// Builds a track from memory.
    pub fn new(
        name: String,
        skeleton: Skeleton,
        motion: Motion,
        known: KnownFrames,
    ) -> Result<Track> {
        check_track(&name, &skeleton, &motion, &known)?;
        let mut poses = forward_kinematics(&skeleton, &motion)?;
        // The viewer draws Y up: a humanoid clip with another up axis (Z-up from Blender or 3ds
        // Max) is turned upright for drawing, as the retarget turns it (`Track::motion` keeps
        // the clip's own world).
        let map = mib_core::HumanoidMap::detect(&skeleton, Some((&motion, 0))).ok();
        let all: Vec<usize> = (0..poses.frames()).collect();
        let upright = map.as_ref().map_or(DQuat::IDENTITY, |m| {
            mib_core::retarget::world_up(m, &poses, &all)
        });
        if upright != DQuat::IDENTITY {
            poses.turn(upright);
        }
        let frames: Vec<&[DVec3]> = (0..poses.frames())
            .map(|f| poses.frame_positions(f))
            .collect();
        let bookkeeping = crate::body::bookkeeping_joints(skeleton.parents(), &frames);
        let (bones, drawn_joints) = bones_to_draw(&skeleton, &bookkeeping);
        // The root trajectory: the first body joint whose position moves (Bandai: Hips under
        // joint_Root), else mib-core's choice (first joint whose rotation changes).
        let moves = |j: usize| {
            let p0 = poses.frame_positions(0)[j];
            (1..poses.frames()).any(|f| !poses.frame_positions(f)[j].abs_diff_eq(p0, 1e-9))
        };
        let trajectory_joint = drawn_joints
            .iter()
            .copied()
            .find(|&j| moves(j))
            .unwrap_or_else(|| mib_core::window::detect_trajectory_joint(&motion));
        let (bounds, size) = extent(&poses, &bones, &drawn_joints);
        let floor = if bounds.is_valid() { bounds.min.y } else { 0.0 };
        let contacts = map
            .as_ref()
            .and_then(|m| foot_contacts(&skeleton, m, &motion, upright));
        Ok(Track {
            name,
            path: None,
            skeleton,
            motion,
            source: None,
            known,
            poses,
            bones,
            drawn_joints,
            bookkeeping,
            trajectory_joint,
            bounds,
            floor,
            size,
            fill: None,
            contacts,
        })
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.motion.frames()
    }

    /// Whether frame `f` was generated (`f` is clamped to the clip).
    pub fn is_generated(&self, f: usize) -> bool {
        !self.known.is_known(f.min(self.frames() - 1))
    }

    /// Global position of the trajectory joint at each frame.
    pub fn trajectory(&self) -> Vec<DVec3> {
        (0..self.frames())
            .map(|f| self.poses.frame_positions(f)[self.trajectory_joint])
            .collect()
    }

    /// The same clip with `motion` and `known` replaced (a fill result).
    pub fn with_motion(&self, name: String, motion: Motion, known: KnownFrames) -> Result<Track> {
        let mut t = Track::new(name, self.skeleton.clone(), motion, known)?;
        t.source = self.source.clone();
        Ok(t)
    }
}

/// Bones and joints to draw: every joint but the `bookkeeping` ones, and every bone but those
/// that start or end at a bookkeeping joint; zero-length bones are left out.
fn bones_to_draw(skeleton: &Skeleton, bookkeeping: &[usize]) -> (Vec<Bone>, Vec<usize>) {
    let n = skeleton.len();
    let body = |j: usize| !bookkeeping.contains(&j);
    let eps = 1e-6;
    let mut bones = Vec::new();
    for j in (0..n).filter(|&j| body(j)) {
        if let Some(p) = skeleton.parents()[j]
            && body(p)
            && skeleton.offsets()[j].length() > eps
        {
            bones.push(Bone {
                from: p,
                to: BoneEnd::Joint(j),
            });
        }
        if let Some(e) = skeleton.end_sites()[j]
            && e.length() > eps
        {
            bones.push(Bone {
                from: j,
                to: BoneEnd::EndSite(e),
            });
        }
    }
    let joints = (0..n).filter(|&j| body(j)).collect();
    (bones, joints)
}

/// Mean global joint position error per frame between two clips of the same topology, over
/// their common frames. Root offsets are compared as they are (no alignment).
pub fn position_error(track: &Track, reference: &Track) -> Result<Vec<f64>> {
    if !track.skeleton.same_topology(&reference.skeleton) {
        let diffs = track.skeleton.topology_differences(&reference.skeleton);
        return Err(Error::Mismatch(format!(
            "{} and {} have different skeletons: {}",
            track.name,
            reference.name,
            diffs.join("; ")
        )));
    }
    let frames = track.frames().min(reference.frames());
    let joints = track.skeleton.len() as f64;
    Ok((0..frames)
        .map(|f| {
            let a = track.poses.frame_positions(f);
            let b = reference.poses.frame_positions(f);
            a.iter().zip(b).map(|(p, q)| p.distance(*q)).sum::<f64>() / joints
        })
        .collect())
}

/// What [`Track::new`] requires: the motion on the skeleton, with frames, finite, and a mask
/// of its length.
fn check_track(
    name: &str,
    skeleton: &Skeleton,
    motion: &Motion,
    known: &KnownFrames,
) -> Result<()> {
    if motion.joints() != skeleton.len() {
        return Err(Error::Mismatch(format!(
            "{name}: motion has {} joints, skeleton {}",
            motion.joints(),
            skeleton.len()
        )));
    }
    if motion.frames() == 0 {
        return Err(Error::InvalidArgument(format!(
            "{name}: the clip has no frames"
        )));
    }
    if known.len() != motion.frames() {
        return Err(Error::Mismatch(format!(
            "{name}: mask covers {} frames, the clip has {}",
            known.len(),
            motion.frames()
        )));
    }
    if !motion.is_finite() {
        return Err(Error::InvalidArgument(format!(
            "{name}: the motion contains NaN or infinite values"
        )));
    }
    Ok(())
}

/// The box every drawn joint and end site stays in over the clip, and the character's size:
/// the largest extent of the first frame's pose.
fn extent(poses: &GlobalPoses, bones: &[Bone], drawn_joints: &[usize]) -> (Bounds, f32) {
    let mut bounds = Bounds::EMPTY;
    for f in 0..poses.frames() {
        let pos = poses.frame_positions(f);
        for &j in drawn_joints {
            bounds.add(pos[j].as_vec3());
        }
        for b in bones {
            if let BoneEnd::EndSite(e) = b.to {
                bounds.add((pos[b.from] + poses.frame_rotations(f)[b.from] * e).as_vec3());
            }
        }
    }
    let mut first = Bounds::EMPTY;
    for &j in drawn_joints {
        first.add(poses.frame_positions(0)[j].as_vec3());
    }
    let size = if first.is_valid() {
        (first.max - first.min).max_element().max(1e-3)
    } else {
        1.0
    };
    (bounds, size)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fixture;

    #[test]
    fn placeholder_root_is_not_drawn_and_error_is_zero_against_itself() {
        let t = fixture::walker_track(12, true).expect("fixture");
        assert_eq!(t.bookkeeping, [0]);
        assert_eq!(t.drawn_joints[0], 1, "placeholder root left out");
        assert!(t.bones.iter().all(|b| b.from != 0));
        assert_eq!(t.trajectory_joint, 1);
        let e = position_error(&t, &t).expect("same topology");
        assert_eq!(e.len(), 12);
        assert!(e.iter().all(|x| *x == 0.0));
        let plain = fixture::walker_track(12, false).expect("fixture");
        assert_eq!(plain.drawn_joints[0], 0);
        assert!(plain.bookkeeping.is_empty());
        assert!(position_error(&t, &plain).is_err());
    }

    #[test]
    fn far_jittering_root_is_left_out_of_bones_bounds_size_and_trajectory() {
        let t = fixture::walker_track_under(24, fixture::TopJoint::FarNoisy).expect("fixture");
        assert_eq!(t.bookkeeping, [0]);
        assert!(!t.drawn_joints.contains(&0));
        assert!(
            t.bones
                .iter()
                .all(|b| b.from != 0 && b.to != BoneEnd::Joint(0))
        );
        assert_eq!(t.trajectory_joint, 1, "the hips, not the jittering root");
        let root = t.poses.frame_positions(0)[0].as_vec3();
        let grown = Bounds {
            min: t.bounds.min - 1.0,
            max: t.bounds.max + 1.0,
        };
        assert!(
            root.cmplt(grown.min).any() || root.cmpgt(grown.max).any(),
            "root {root} inside the body's bounds {:?}",
            t.bounds
        );
        assert!(t.size < 200.0, "size {} counts the root", t.size);
    }
}
