//! Windowing and canonicalisation (the LaFAN1 preprocessing, generalised).
//!
//! A window is `N` consecutive frames taken every `offset` frames. Each window is canonicalised
//! by one rigid transform `T` of the whole character: the trajectory joint's XZ position is
//! centred on its mean over the window and the character is turned about +Y so that the
//! trajectory joint's forward axis, projected on the ground, points along +X at the facing frame.
//! `T` is folded into the trajectory joint's local pose (`L' = P⁻¹ · T · P · L`, `P` the global
//! pose of its parent), so the trajectory joint and its descendants move rigidly while static
//! ancestors (Bandai's `joint_Root`) keep their local pose. When the trajectory joint is joint 0,
//! as in LaFAN1, this is exactly the textbook preprocessing.

use crate::error::{Error, Result};
use crate::fk::forward_kinematics_frame;
use crate::motion::Motion;
use crate::skeleton::Skeleton;
use glam::{DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// A rigid transform `p ↦ rot · p + pos`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// Rotation part.
    pub rot: DQuat,
    /// Translation part.
    pub pos: DVec3,
}

impl Rigid {
    /// The identity transform.
    pub const IDENTITY: Rigid = Rigid {
        rot: DQuat::IDENTITY,
        pos: DVec3::ZERO,
    };

    /// The inverse transform.
    pub fn inverse(self) -> Rigid {
        let inv = self.rot.inverse();
        Rigid {
            rot: inv,
            pos: -(inv * self.pos),
        }
    }

    /// Applies the transform to a point.
    pub fn transform_point(self, p: DVec3) -> DVec3 {
        self.rot * p + self.pos
    }
}

impl std::ops::Mul for Rigid {
    type Output = Rigid;

    /// `self ∘ other` (apply `other` first).
    fn mul(self, other: Rigid) -> Rigid {
        Rigid {
            rot: self.rot * other.rot,
            pos: self.rot * other.pos + self.pos,
        }
    }
}

/// How windows are canonicalised. `None` fields are chosen automatically.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Canonical {
    /// The joint that carries the trajectory. Auto: the first joint (file order) whose rotation
    /// varies over the clip (LaFAN1: joint 0; Bandai: `Hips`).
    pub trajectory_joint: Option<usize>,
    /// The trajectory joint's local forward axis. Auto: +Y when the trajectory joint is joint 0
    /// (LaFAN1), +Z otherwise (Bandai's `Hips`).
    pub forward_axis: Option<DVec3>,
    /// The frame at which the character is turned to face +X (LaFAN1: 9).
    pub facing_frame: usize,
}

impl Default for Canonical {
    fn default() -> Self {
        Canonical {
            trajectory_joint: None,
            forward_axis: None,
            facing_frame: 9,
        }
    }
}

/// Canonicalisation settings with every automatic choice made.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResolvedCanonical {
    /// The trajectory joint.
    pub trajectory_joint: usize,
    /// Its local forward axis.
    pub forward_axis: DVec3,
    /// The facing frame.
    pub facing_frame: usize,
}

/// The first joint whose local rotation changes over the clip (joint 0 if none does).
pub fn detect_trajectory_joint(motion: &Motion) -> usize {
    let j = motion.joints();
    (0..j)
        .find(|&joint| {
            let q0 = motion.rotation(0, joint);
            (1..motion.frames()).any(|f| motion.rotation(f, joint).dot(q0).abs() < 1.0 - 1e-12)
        })
        .unwrap_or(0)
}

impl Canonical {
    /// Makes the automatic choices for `motion`.
    pub fn resolve(&self, skeleton: &Skeleton, motion: &Motion) -> Result<ResolvedCanonical> {
        let trajectory_joint = self
            .trajectory_joint
            .unwrap_or_else(|| detect_trajectory_joint(motion));
        if trajectory_joint >= skeleton.len() {
            return Err(Error::InvalidArgument(format!(
                "trajectory joint {trajectory_joint} outside the skeleton's {} joints",
                skeleton.len()
            )));
        }
        let forward_axis = self.forward_axis.unwrap_or(if trajectory_joint == 0 {
            DVec3::Y
        } else {
            DVec3::Z
        });
        Ok(ResolvedCanonical {
            trajectory_joint,
            forward_axis,
            facing_frame: self.facing_frame,
        })
    }
}

/// Global pose of `joint` and of its parent at frame `f`.
fn joint_and_parent_global(
    skeleton: &Skeleton,
    motion: &Motion,
    f: usize,
    joint: usize,
) -> (Rigid, Rigid) {
    // Walk the chain root → joint.
    let mut chain = vec![joint];
    while let Some(p) = skeleton.parents()[*chain.last().unwrap_or(&0)] {
        chain.push(p);
    }
    let mut parent = Rigid::IDENTITY;
    let mut g = Rigid::IDENTITY;
    for &j in chain.iter().rev() {
        parent = g;
        g = g * Rigid {
            rot: motion.rotation(f, j),
            pos: motion.translation(f, j),
        };
    }
    (g, parent)
}

/// The canonicalising transform of a window (see the module docs).
pub fn canonical_transform(
    skeleton: &Skeleton,
    window: &Motion,
    c: &ResolvedCanonical,
) -> Result<Rigid> {
    if c.facing_frame >= window.frames() {
        return Err(Error::InvalidArgument(format!(
            "facing frame {} outside the window's {} frames",
            c.facing_frame,
            window.frames()
        )));
    }
    let mut mean = DVec3::ZERO;
    let mut facing = Rigid::IDENTITY;
    for f in 0..window.frames() {
        let (g, _) = joint_and_parent_global(skeleton, window, f, c.trajectory_joint);
        mean += g.pos;
        if f == c.facing_frame {
            facing = g;
        }
    }
    mean /= window.frames() as f64;
    let fwd = facing.rot * c.forward_axis;
    let rot = if fwd.x.abs() + fwd.z.abs() > 1e-12 {
        DQuat::from_rotation_y(fwd.z.atan2(fwd.x))
    } else {
        DQuat::IDENTITY
    };
    let centre = DVec3::new(mean.x, 0.0, mean.z);
    Ok(Rigid {
        rot,
        pos: -(rot * centre),
    })
}

/// Applies a rigid transform of the whole character to `motion`, folded into the trajectory
/// joint's local pose.
pub fn apply_to_trajectory(
    skeleton: &Skeleton,
    motion: &mut Motion,
    trajectory_joint: usize,
    t: Rigid,
) {
    let j = motion.joints();
    for f in 0..motion.frames() {
        let (_, parent) = joint_and_parent_global(skeleton, motion, f, trajectory_joint);
        let local = Rigid {
            rot: motion.rotation(f, trajectory_joint),
            pos: motion.translation(f, trajectory_joint),
        };
        let new = parent.inverse() * t * parent * local;
        motion.rotations_mut()[f * j + trajectory_joint] = new.rot;
        motion.translations_mut()[f * j + trajectory_joint] = new.pos;
    }
}

/// Canonicalises a window in place and returns the transform applied (its inverse undoes it).
pub fn canonicalize(
    skeleton: &Skeleton,
    window: &mut Motion,
    c: &ResolvedCanonical,
) -> Result<Rigid> {
    let t = canonical_transform(skeleton, window, c)?;
    apply_to_trajectory(skeleton, window, c.trajectory_joint, t);
    Ok(t)
}

/// Start frames of the windows of a clip, as the LaFAN1 code loops: `0, offset, 2·offset, …`
/// while `start + window < frames` — a window ending exactly on the clip's last frame is not
/// taken. (This is the convention behind REFERENCE.md's window counts: 10,927 train and 1,184 val
/// windows of 50/20 on Bandai-2.)
pub fn window_starts(frames: usize, window: usize, offset: usize) -> Vec<usize> {
    if window == 0 || offset == 0 {
        return Vec::new();
    }
    (0..)
        .map(|i| i * offset)
        .take_while(|s| s + window < frames)
        .collect()
}

/// Cuts canonicalised windows out of a clip.
pub fn canonical_windows(
    skeleton: &Skeleton,
    motion: &Motion,
    starts: &[usize],
    window: usize,
    c: &ResolvedCanonical,
) -> Result<Vec<Motion>> {
    starts
        .iter()
        .map(|&s| {
            let mut w = motion.slice(s..s + window)?;
            canonicalize(skeleton, &mut w, c)?;
            Ok(w)
        })
        .collect()
}

/// Global positions of one frame (convenience for callers that need FK of a single frame).
pub fn frame_global_positions(skeleton: &Skeleton, motion: &Motion, f: usize) -> Vec<DVec3> {
    let j = skeleton.len();
    let mut r = vec![DQuat::IDENTITY; j];
    let mut p = vec![DVec3::ZERO; j];
    forward_kinematics_frame(
        skeleton.parents(),
        motion.frame_rotations(f),
        motion.frame_translations(f),
        &mut r,
        &mut p,
    );
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fk::forward_kinematics;
    use crate::skeleton::Channel;

    fn bandai_like() -> (Skeleton, Motion) {
        let six = Channel::POSITION_ZXY.to_vec();
        let s = Skeleton::new(
            vec!["static".into(), "hips".into(), "spine".into()],
            vec![None, Some(0), Some(1)],
            vec![
                DVec3::ZERO,
                DVec3::new(0.0, 90.0, 0.0),
                DVec3::new(0.0, 10.0, 0.0),
            ],
            vec![six.clone(), six.clone(), six],
            vec![None, None, Some(DVec3::Y)],
        )
        .expect("valid");
        let frames = 20;
        let mut rot = Vec::new();
        let mut pos = Vec::new();
        for f in 0..frames {
            let a = 0.3 + 0.02 * f as f64;
            rot.extend([
                DQuat::IDENTITY,
                DQuat::from_rotation_y(a),
                DQuat::from_rotation_x(0.1 * a),
            ]);
            pos.extend([
                DVec3::ZERO,
                DVec3::new(100.0 + f as f64, 90.0, -50.0 + 2.0 * f as f64),
                DVec3::new(0.0, 10.0, 0.0),
            ]);
        }
        (s, Motion::new(3, 1.0 / 30.0, rot, pos).expect("valid"))
    }

    #[test]
    fn canonical_window_is_centred_and_faces_x() {
        let (s, m) = bandai_like();
        let c = Canonical::default().resolve(&s, &m).expect("resolves");
        assert_eq!(c.trajectory_joint, 1);
        let mut w = m.slice(2..17).expect("slice");
        let before = forward_kinematics(&s, &w).expect("matching joints");
        let t = canonicalize(&s, &mut w, &c).expect("canon");
        let after = forward_kinematics(&s, &w).expect("matching joints");
        // Centred: mean XZ of hips is 0.
        let mean: DVec3 = (0..w.frames())
            .map(|f| after.positions()[f * 3 + 1])
            .sum::<DVec3>()
            / w.frames() as f64;
        assert!(mean.x.abs() < 1e-9 && mean.z.abs() < 1e-9, "{mean}");
        // Facing: hips' +Z projected on XZ points to +X at frame 9.
        let fwd = after.rotations()[9 * 3 + 1] * DVec3::Z;
        assert!(fwd.z.abs() < 1e-9 && fwd.x > 0.0, "{fwd}");
        // Rigid: every descendant moved by T, the static ancestor did not.
        for f in 0..w.frames() {
            for j in 1..3 {
                let want = t.transform_point(before.positions()[f * 3 + j]);
                assert!(after.positions()[f * 3 + j].abs_diff_eq(want, 1e-9));
            }
            assert_eq!(after.positions()[f * 3], DVec3::ZERO);
        }
        // The inverse restores the window.
        apply_to_trajectory(&s, &mut w, 1, t.inverse());
        let back = forward_kinematics(&s, &w).expect("matching joints");
        for (a, b) in back.positions().iter().zip(before.positions()) {
            assert!(a.abs_diff_eq(*b, 1e-9));
        }
    }

    #[test]
    fn window_starts_follow_the_lafan1_loop() {
        assert_eq!(window_starts(90, 50, 20), vec![0, 20]);
        assert_eq!(window_starts(91, 50, 20), vec![0, 20, 40]);
        assert!(window_starts(50, 50, 20).is_empty());
    }
}
