//! Transitions between two clips, the in-game case: the end of clip A and the start of clip B
//! are kept, and the model generates the frames between them.
//!
//! [`Inbetweener::transition`] (on a [`Target`]: the model's own skeleton, or any humanoid
//! through its [`Character`](crate::Character)) takes the last frames of A and the first frames
//! of B as known frames around a gap of the requested length, fills it as [`Inbetweener::fill`]
//! would, and gives back the whole play-through: A, the generated frames, then B. By default B
//! is first placed where A leaves off ([`Placement::FollowA`]), because game clips are authored
//! at their own origin.

use std::ops::Range;

use glam::{DQuat, DVec3};
use mib_core::{HumanoidMap, KnownFrames, Motion, Role, Skeleton, forward_kinematics};

use crate::error::{Error, Result};
use crate::fill::inbetweener::Inbetweener;
use crate::fill::options::FillOptions;
use crate::fill::target::Target;

/// Frames of A's end whose mean hips velocity carries B's start forward (at most).
const VELOCITY_FRAMES: usize = 5;

/// Where clip B is put for a transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[non_exhaustive]
pub enum Placement {
    /// B continues A: turned about the up axis so that its first frame faces the way A's last
    /// frame does, and moved along the floor so that its hips start where A's last hips velocity
    /// carries them over the transition. B keeps its own height. What a game wants when each
    /// clip is authored at its own origin.
    #[default]
    FollowA,
    /// B stays where its own data puts it: both clips are already in one world.
    AsGiven,
}

/// Options of one transition.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransitionOptions {
    /// The fill's options (sampler, seed, clean-up, …).
    pub fill: FillOptions,
    /// Frames of A's end, and of B's start, kept as known frames. `None` (the default): as many
    /// as fill the model's window around the transition, split evenly, at most each clip's length
    /// — the context the model was trained with.
    pub context: Option<usize>,
    /// Where B is put.
    pub placement: Placement,
}

/// The rigid motion that places clip B: a turn `rotation` about the up axis through `pivot`,
/// then a move by `translation`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RootPlacement {
    /// The turn (about the up axis).
    pub rotation: DQuat,
    /// The point the turn is about (B's first hips position).
    pub pivot: DVec3,
    /// The move after the turn (along the floor).
    pub translation: DVec3,
}

impl RootPlacement {
    /// No change.
    pub const IDENTITY: RootPlacement = RootPlacement {
        rotation: DQuat::IDENTITY,
        pivot: DVec3::ZERO,
        translation: DVec3::ZERO,
    };

    /// The placement of a world point.
    pub fn point(&self, p: DVec3) -> DVec3 {
        self.rotation * (p - self.pivot) + self.pivot + self.translation
    }

    /// Places a whole motion of `skeleton`: every root joint (whose local transform is its
    /// world transform) is turned and moved, and so is everything below it.
    pub fn apply(&self, skeleton: &Skeleton, motion: &mut Motion) -> Result<()> {
        if motion.joints() != skeleton.len() {
            return Err(Error::SkeletonMismatch {
                message: format!(
                    "the motion has {} joints, the skeleton {}",
                    motion.joints(),
                    skeleton.len()
                ),
            });
        }
        let n = skeleton.len();
        let roots: Vec<usize> = (0..n)
            .filter(|&j| skeleton.parents()[j].is_none())
            .collect();
        for f in 0..motion.frames() {
            for &r in &roots {
                let i = f * n + r;
                let q = motion.rotations()[i];
                let t = motion.translations()[i];
                motion.rotations_mut()[i] = (self.rotation * q).normalize();
                motion.translations_mut()[i] = self.point(t);
            }
        }
        Ok(())
    }
}

/// A generated transition: clip A, the generated frames, then clip B (placed), as one motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// A's frames, the generated frames, B's frames (after [`Transition::placement`]).
    pub motion: Motion,
    /// Which frames of `motion` are known (all but `generated`).
    pub known: KnownFrames,
    /// The generated frames in `motion`: `a.frames()..a.frames() + frames`.
    pub generated: Range<usize>,
    /// Frames of A's end and of B's start that the model saw as known frames.
    pub context: (usize, usize),
    /// How B was placed (identity under [`Placement::AsGiven`]).
    pub placement: RootPlacement,
}

impl Transition {
    /// The generated frames alone.
    pub fn frames(&self) -> Result<Motion> {
        Ok(self.motion.slice(self.generated.clone())?)
    }
}

/// What the two entry points share: the clip's skeleton, its hips, its up direction.
struct Rig<'a> {
    skeleton: &'a Skeleton,
    map: Option<&'a HumanoidMap>,
    up: DVec3,
}

impl Inbetweener {
    /// A transition of `frames` generated frames from the end of `a` to the start of `b` (see
    /// the module documentation), on `target`: both clips must be motions of the target's
    /// skeleton at one frame time ([`Inbetweener::target`] of clip A decides it). Gap rules are
    /// those of [`Inbetweener::fill`] under `opts.fill.gaps`. Known frames of A and B come back
    /// bit for bit (B after its placement).
    pub fn transition(
        &self,
        target: &Target,
        a: &Motion,
        b: &Motion,
        frames: usize,
        opts: &TransitionOptions,
    ) -> Result<Transition> {
        let (rig, ratio) = match target {
            Target::Model => (
                Rig {
                    skeleton: self.skeleton(),
                    map: self.humanoid.as_ref(),
                    up: self.ground(target).up,
                },
                1.0,
            ),
            Target::Character(character) => (
                Rig {
                    skeleton: character.skeleton(),
                    map: Some(character.map()),
                    up: self.ground(target).up,
                },
                // Clip frames per model frame, for the default context.
                self.frame_time()
                    .filter(|_| !self.runs_at_rate(a.frame_time()))
                    .map_or(1.0, |t| t / a.frame_time()),
            ),
        };
        let context = self.transition_context(a, b, frames, opts, ratio)?;
        transition_on(&rig, a, b, frames, context, opts.placement, |m, k| {
            self.fill(target, m, k, &opts.fill)
        })
    }

    /// The known frames taken from each clip: the caller's, or as many as fill the model's
    /// window (`ratio` clip frames per model frame) around the gap; at least 1, at most each
    /// clip's length.
    fn transition_context(
        &self,
        a: &Motion,
        b: &Motion,
        frames: usize,
        opts: &TransitionOptions,
        ratio: f64,
    ) -> Result<(usize, usize)> {
        if a.frames() == 0 || b.frames() == 0 {
            return Err(Error::Fill(
                "a transition needs frames in both clips".into(),
            ));
        }
        if frames == 0 {
            return Err(Error::Fill(
                "a transition needs at least one generated frame".into(),
            ));
        }
        let (ca, cb) = match opts.context {
            Some(0) => {
                return Err(Error::Fill(
                    "a transition needs at least one context frame of each clip".into(),
                ));
            }
            Some(c) => (c, c),
            None => {
                let window = (self.window() as f64 * ratio).floor() as usize;
                let total = window.saturating_sub(frames).max(2);
                (total.div_ceil(2), total / 2)
            }
        };
        Ok((ca.clamp(1, a.frames()), cb.clamp(1, b.frames())))
    }
}

/// Places B, lays out A's context, the gap and B's context, fills that window with `fill`, and
/// assembles the play-through.
fn transition_on(
    rig: &Rig<'_>,
    a: &Motion,
    b: &Motion,
    frames: usize,
    (ca, cb): (usize, usize),
    placement: Placement,
    fill: impl FnOnce(&Motion, &KnownFrames) -> Result<Motion>,
) -> Result<Transition> {
    let n = rig.skeleton.len();
    for (name, m) in [("A", a), ("B", b)] {
        if m.joints() != n {
            return Err(Error::SkeletonMismatch {
                message: format!("clip {name} has {} joints, the skeleton {n}", m.joints()),
            });
        }
    }
    let dt = a.frame_time();
    if (b.frame_time() - dt).abs() > 1e-6 * dt {
        return Err(Error::Fill(format!(
            "clip A runs at {:.3} fps and clip B at {:.3} fps; a transition needs one frame rate",
            1.0 / dt,
            1.0 / b.frame_time()
        )));
    }
    let placement = match placement {
        Placement::AsGiven => RootPlacement::IDENTITY,
        Placement::FollowA => follow(rig, a, b, frames)?,
    };
    let mut placed = b.clone();
    placement.apply(rig.skeleton, &mut placed)?;

    // The window the model fills: A's context, the gap (A's last frame as a placeholder), B's
    // context.
    let last_a = a.slice(a.frames() - 1..a.frames())?;
    let parts = [
        a.slice(a.frames() - ca..a.frames())?,
        repeat(&last_a, frames)?,
        placed.slice(0..cb)?,
    ];
    let window = concat(&parts, dt)?;
    let window_known = KnownFrames::from_gaps(window.frames(), &[ca..ca + frames])?;
    let filled = fill(&window, &window_known)?;

    let generated = a.frames()..a.frames() + frames;
    let motion = concat(&[a.clone(), filled.slice(ca..ca + frames)?, placed], dt)?;
    let known = KnownFrames::from_gaps(motion.frames(), std::slice::from_ref(&generated))?;
    Ok(Transition {
        motion,
        known,
        generated,
        context: (ca, cb),
        placement,
    })
}

/// [`Placement::FollowA`]: B's first frame turned to A's last heading, its hips moved to where
/// A's last hips velocity carries them over `frames + 1` frames.
fn follow(rig: &Rig<'_>, a: &Motion, b: &Motion, frames: usize) -> Result<RootPlacement> {
    let hips = rig.map.and_then(|m| m.joint(Role::Hips)).unwrap_or(0);
    let a_end = a.slice(a.frames().saturating_sub(VELOCITY_FRAMES + 1)..a.frames())?;
    let a_poses = forward_kinematics(rig.skeleton, &a_end)?;
    let b_first = forward_kinematics(rig.skeleton, &b.slice(0..1)?)?;
    let last = a_poses.frames() - 1;
    let (qa, pa) = (
        a_poses.frame_rotations(last)[hips],
        a_poses.frame_positions(last)[hips],
    );
    let (qb, pb) = (
        b_first.frame_rotations(0)[hips],
        b_first.frame_positions(0)[hips],
    );
    let up = rig.up.normalize();
    let along_floor = |v: DVec3| v - up * v.dot(up);
    let velocity = if last > 0 {
        along_floor(pa - a_poses.frame_positions(0)[hips]) / last as f64
    } else {
        DVec3::ZERO
    };
    let target = pa + velocity * (frames + 1) as f64;
    Ok(RootPlacement {
        rotation: twist(qa * qb.inverse(), up),
        pivot: pb,
        translation: along_floor(target - pb),
    })
}

/// The part of `q` that turns about `axis` (swing-twist decomposition); identity when `q` is a
/// half turn about an axis across `axis`.
fn twist(q: DQuat, axis: DVec3) -> DQuat {
    let v = DVec3::new(q.x, q.y, q.z);
    let p = axis * v.dot(axis);
    let t = DQuat::from_xyzw(p.x, p.y, p.z, q.w);
    if t.length_squared() < 1e-12 {
        DQuat::IDENTITY
    } else {
        t.normalize()
    }
}

/// `frames` copies of a one-frame motion.
fn repeat(frame: &Motion, frames: usize) -> Result<Motion> {
    Ok(Motion::new(
        frame.joints(),
        frame.frame_time(),
        frame.rotations().repeat(frames),
        frame.translations().repeat(frames),
    )?)
}

/// Motions of one skeleton, end to end.
fn concat(parts: &[Motion], frame_time: f64) -> Result<Motion> {
    let joints = parts[0].joints();
    Ok(Motion::new(
        joints,
        frame_time,
        parts
            .iter()
            .flat_map(|m| m.rotations().iter().copied())
            .collect(),
        parts
            .iter()
            .flat_map(|m| m.translations().iter().copied())
            .collect(),
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::bundle::tests::{small_bundle_bytes, small_meta};
    use crate::sampling::sampler::SamplerKind;

    fn clip(frames: usize, heading: f64, start: DVec3, speed: f64) -> Motion {
        let mut rot = Vec::new();
        let mut pos = Vec::new();
        let turn = DQuat::from_rotation_y(heading);
        for f in 0..frames {
            let a = 0.1 * f as f64;
            rot.extend([
                turn,
                DQuat::from_rotation_x(0.3 * a.sin()),
                DQuat::from_rotation_z(0.2 * a.cos()),
            ]);
            pos.extend([
                start + turn * DVec3::new(0.0, 0.0, speed * f as f64),
                DVec3::Y,
                DVec3::Y,
            ]);
        }
        Motion::new(3, 1.0 / 30.0, rot, pos).expect("valid")
    }

    fn opts() -> TransitionOptions {
        TransitionOptions {
            fill: FillOptions {
                sampler: SamplerKind::Ddim { steps: 3 },
                ..FillOptions::default()
            },
            ..TransitionOptions::default()
        }
    }

    #[test]
    fn a_and_placed_b_come_back_bit_for_bit() {
        let inb = Inbetweener::from_bytes(small_bundle_bytes(&small_meta(true))).expect("bundle");
        let a = clip(40, 0.0, DVec3::new(0.0, 90.0, 0.0), 2.0);
        let b = clip(30, 1.2, DVec3::new(500.0, 85.0, -300.0), 3.0);
        let t = inb
            .transition(&Target::Model, &a, &b, 10, &opts())
            .expect("transition");
        assert_eq!(t.generated, 40..50);
        assert_eq!(t.motion.frames(), 80);
        // The small model's window is 50: 40 context frames, 20 from each clip.
        assert_eq!(t.context, (20, 20));
        for f in 0..40 {
            assert_eq!(t.motion.frame_rotations(f), a.frame_rotations(f));
            assert_eq!(t.motion.frame_translations(f), a.frame_translations(f));
        }
        let mut placed = b.clone();
        t.placement
            .apply(inb.skeleton(), &mut placed)
            .expect("places");
        for f in 0..30 {
            assert_eq!(t.motion.frame_rotations(50 + f), placed.frame_rotations(f));
            assert_eq!(
                t.motion.frame_translations(50 + f),
                placed.frame_translations(f)
            );
        }
        // B faces A's heading and starts where A's velocity (2 per frame along +Z) leads: 11
        // frames after A's last hips position, at B's own height.
        let start = placed.translation(0, 0);
        let expected = a.translation(39, 0) + DVec3::new(0.0, -5.0, 22.0);
        assert!((start - expected).length() < 1e-9, "{start} vs {expected}");
        let facing = placed.rotation(0, 0) * DVec3::Z;
        assert!((facing - DVec3::Z).length() < 1e-9, "{facing}");
        // Deterministic, and the generated frames are unit rotations.
        assert_eq!(
            inb.transition(&Target::Model, &a, &b, 10, &opts())
                .expect("again"),
            t
        );
        for q in t.frames().expect("slice").rotations() {
            assert!((q.length() - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn as_given_keeps_b_and_bad_requests_are_errors() {
        let inb = Inbetweener::from_bytes(small_bundle_bytes(&small_meta(false))).expect("bundle");
        let a = clip(12, 0.0, DVec3::ZERO, 1.0);
        let b = clip(12, 0.5, DVec3::X, 1.0);
        let given = TransitionOptions {
            placement: Placement::AsGiven,
            context: Some(4),
            ..opts()
        };
        let t = inb
            .transition(&Target::Model, &a, &b, 6, &given)
            .expect("transition");
        assert_eq!(t.placement, RootPlacement::IDENTITY);
        assert_eq!(t.context, (4, 4));
        assert_eq!(t.motion.frame_translations(18), b.frame_translations(0));
        assert!(inb.transition(&Target::Model, &a, &b, 0, &opts()).is_err());
        let trained = TransitionOptions {
            fill: FillOptions {
                gaps: crate::fill::options::GapPolicy::Trained,
                ..opts().fill
            },
            ..opts()
        };
        assert!(
            inb.transition(&Target::Model, &a, &b, 16, &trained)
                .expect_err("over the small model's 15 frames")
                .to_string()
                .contains("at most 15")
        );
        // By default a transition longer than the trained gaps is filled.
        let long = inb
            .transition(&Target::Model, &a, &b, 16, &opts())
            .expect("a 16-frame transition");
        assert_eq!(long.generated.len(), 16);
        let slow = Motion::new(
            3,
            1.0 / 60.0,
            b.rotations().to_vec(),
            b.translations().to_vec(),
        )
        .expect("valid");
        assert!(
            inb.transition(&Target::Model, &a, &slow, 6, &opts())
                .is_err()
        );
        let zero = TransitionOptions {
            context: Some(0),
            ..opts()
        };
        assert!(inb.transition(&Target::Model, &a, &b, 6, &zero).is_err());
    }
}
