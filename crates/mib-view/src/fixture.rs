//! Small generated clips for tests and demos: a stick-figure walker (hips, spine, head, arms,
//! legs) that moves along +X swinging its limbs, optionally under a bookkeeping root like
//! Bandai's `joint_Root` (static at the origin, near or metres away from the hips). Generated in
//! code, so no dataset file is ever needed or committed.

use crate::error::Result;
use crate::track::Track;
use glam::{DQuat, DVec3};
use mib_core::{Channel, KnownFrames, Motion, Skeleton};

const ROT: [Channel; 3] = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];
const ALL: [Channel; 6] = Channel::POSITION_ZXY;

/// A joint of the walker: name, parent (index into the list), offset, End Site offset.
type JointSpec = (&'static str, Option<usize>, [f64; 3], Option<[f64; 3]>);

/// What sits above the walker's hips.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TopJoint {
    /// Nothing: the hips are the root.
    None,
    /// A static `joint_Root` at the origin, the hips starting 95 cm above it.
    Origin,
    /// Bandai as `mib fill` writes it: a `joint_Root` at the origin whose channels jitter by
    /// model noise (1e-4 cm, 1e-5 rad), the hips starting 4.3 m away (the offset of the Bandai
    /// sample clip).
    FarNoisy,
}

/// The walker's skeleton (units: cm, about 170 tall, Y up) and `frames` frames of motion at
/// 30 fps. With `placeholder_root`, joint 0 is a static `joint_Root` at the origin
/// ([`TopJoint::Origin`]).
pub fn walker(frames: usize, placeholder_root: bool) -> Result<(Skeleton, Motion)> {
    walker_under(
        frames,
        if placeholder_root {
            TopJoint::Origin
        } else {
            TopJoint::None
        },
    )
}

/// The walker under `top`: see [`walker`].
pub fn walker_under(frames: usize, top: TopJoint) -> Result<(Skeleton, Motion)> {
    let placeholder_root = top != TopJoint::None;
    let hips_offset = if top == TopJoint::FarNoisy {
        [4.6, 95.0, -427.2]
    } else {
        [0.0, 95.0, 0.0]
    };
    let body: [JointSpec; 11] = [
        ("Hips", None, hips_offset, None),
        ("Spine", Some(0), [0.0, 25.0, 0.0], None),
        ("Head", Some(1), [0.0, 35.0, 0.0], Some([0.0, 18.0, 0.0])),
        ("LeftUpLeg", Some(0), [0.0, -5.0, 10.0], None),
        (
            "LeftLeg",
            Some(3),
            [0.0, -45.0, 0.0],
            Some([0.0, -45.0, 0.0]),
        ),
        ("RightUpLeg", Some(0), [0.0, -5.0, -10.0], None),
        (
            "RightLeg",
            Some(5),
            [0.0, -45.0, 0.0],
            Some([0.0, -45.0, 0.0]),
        ),
        ("LeftArm", Some(1), [0.0, 30.0, 20.0], None),
        (
            "LeftForeArm",
            Some(7),
            [0.0, -28.0, 0.0],
            Some([0.0, -25.0, 0.0]),
        ),
        ("RightArm", Some(1), [0.0, 30.0, -20.0], None),
        (
            "RightForeArm",
            Some(9),
            [0.0, -28.0, 0.0],
            Some([0.0, -25.0, 0.0]),
        ),
    ];
    let shift = usize::from(placeholder_root);
    let mut names = Vec::new();
    let mut parents = Vec::new();
    let mut offsets = Vec::new();
    let mut channels = Vec::new();
    let mut end_sites = Vec::new();
    if placeholder_root {
        names.push("joint_Root".to_string());
        parents.push(None);
        offsets.push(DVec3::ZERO);
        channels.push(ALL.to_vec());
        end_sites.push(None);
    }
    for (i, (name, parent, offset, end)) in body.iter().enumerate() {
        names.push((*name).to_string());
        parents.push(match parent {
            Some(p) => Some(p + shift),
            None if placeholder_root => Some(0),
            None => None,
        });
        offsets.push(DVec3::from_array(*offset));
        channels.push(if i == 0 { ALL.to_vec() } else { ROT.to_vec() });
        end_sites.push(end.map(DVec3::from_array));
    }
    let skeleton = Skeleton::new(names, parents, offsets.clone(), channels, end_sites)?;
    let joints = skeleton.len();
    let mut rotations = Vec::with_capacity(frames * joints);
    let mut translations = Vec::with_capacity(frames * joints);
    for f in 0..frames {
        let t = f as f64 / 30.0;
        let phase = t * std::f64::consts::TAU;
        let swing = 0.5 * phase.sin();
        for (j, offset) in offsets.iter().enumerate() {
            let b = j.wrapping_sub(shift);
            let noise = if top == TopJoint::FarNoisy {
                (f as f64 * 1.7).sin()
            } else {
                0.0
            };
            let rot = match (placeholder_root && j == 0, b) {
                (true, _) => DQuat::from_rotation_y(1e-5 * noise),
                (false, 3) | (false, 9) => DQuat::from_rotation_z(swing),
                (false, 5) | (false, 7) => DQuat::from_rotation_z(-swing),
                (false, 4) | (false, 6) => DQuat::from_rotation_z(-0.4 * (1.0 + phase.cos())),
                _ => DQuat::IDENTITY,
            };
            let pos = if b == 0 {
                *offset + DVec3::new(150.0 * t, 3.0 * (2.0 * phase).cos(), 0.0)
            } else if placeholder_root && j == 0 {
                DVec3::splat(1e-4 * noise)
            } else {
                *offset
            };
            rotations.push(rot);
            translations.push(pos);
        }
    }
    let motion = Motion::new(joints, 1.0 / 30.0, rotations, translations)?;
    Ok((skeleton, motion))
}

/// The walker as a viewer track with every frame kept.
pub fn walker_track(frames: usize, placeholder_root: bool) -> Result<Track> {
    let (s, m) = walker(frames, placeholder_root)?;
    Track::new("walker".into(), s, m, KnownFrames::all(frames))
}

/// The walker under `top` as a viewer track with every frame kept.
pub fn walker_track_under(frames: usize, top: TopJoint) -> Result<Track> {
    let (s, m) = walker_under(frames, top)?;
    Track::new("walker".into(), s, m, KnownFrames::all(frames))
}
