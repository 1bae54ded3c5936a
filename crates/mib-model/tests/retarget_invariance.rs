//! Exact invariance of foreign-skeleton fills: the same world motion described on another
//! skeleton — every joint's rest frame rotated and its channels compensated, Mixamo names,
//! other Euler orders, inches or metres instead of centimetres, Z up, 60 fps instead of 30 —
//! must fill to the same world positions once the description is undone. A retarget that
//! reads local axes, rest poses, names, units or the frame rate fails this; one that works from
//! what the bones do in the world passes, whatever the rest pose.
//!
//! The clip is the Bandai-Namco sample bundled with the CLI (the model's own skeleton), filled
//! through the foreign-skeleton path ([`Inbetweener::fill_character`]) in both descriptions.

use std::path::Path;

use glam::{DQuat, DVec3};
use mib_core::{
    BvhClip, Channel, KnownFrames, Motion, Skeleton, forward_kinematics, write_bvh_string,
};
use mib_model::{Character, FillOptions, Inbetweener, Target};

const SAMPLE: &str = include_str!("../../mib-cli/assets/sample.bvh");
const INCH: f64 = 2.54;

/// Mixamo's name for each Bandai joint.
fn mixamo(name: &str) -> String {
    let m = match name {
        "joint_Root" => "Reference",
        "Hips" => "Hips",
        "Spine" => "Spine1",
        "Chest" => "Spine2",
        "Neck" => "Neck",
        "Head" => "Head",
        "Shoulder_L" => "LeftShoulder",
        "UpperArm_L" => "LeftArm",
        "LowerArm_L" => "LeftForeArm",
        "Hand_L" => "LeftHand",
        "Shoulder_R" => "RightShoulder",
        "UpperArm_R" => "RightArm",
        "LowerArm_R" => "RightForeArm",
        "Hand_R" => "RightHand",
        "UpperLeg_L" => "LeftUpLeg",
        "LowerLeg_L" => "LeftLeg",
        "Foot_L" => "LeftFoot",
        "Toes_L" => "LeftToeBase",
        "UpperLeg_R" => "RightUpLeg",
        "LowerLeg_R" => "RightLeg",
        "Foot_R" => "RightFoot",
        "Toes_R" => "RightToeBase",
        other => other,
    };
    format!("mixamorig5:{m}")
}

/// A fixed, well-spread rotation per joint (deterministic; no two alike).
fn rest_turn(j: usize) -> DQuat {
    let a = j as f64 + 1.0;
    let axis = DVec3::new((a * 1.3).sin(), (a * 2.1).cos(), (a * 0.7).sin() + 0.3).normalize();
    DQuat::from_axis_angle(axis, 0.4 + (a * 0.9).sin().abs() * 2.5)
}

/// The six Euler orders, one per joint in turn, positions first where the joint has them.
fn channels(j: usize, had_position: bool) -> Vec<Channel> {
    use Channel::*;
    let orders = [
        [Xrotation, Yrotation, Zrotation],
        [Yrotation, Zrotation, Xrotation],
        [Zrotation, Yrotation, Xrotation],
        [Xrotation, Zrotation, Yrotation],
        [Yrotation, Xrotation, Zrotation],
        [Zrotation, Xrotation, Yrotation],
    ];
    let mut c = if had_position {
        vec![Xposition, Yposition, Zposition]
    } else {
        Vec::new()
    };
    c.extend(orders[j % 6]);
    c
}

/// The clip described on a disguised skeleton: rest frames turned by `rest_turn`, channels
/// compensated (`L' = C_parent⁻¹ · L · C`, offsets `C_parent⁻¹ · o`), Mixamo names, other Euler
/// orders, inches. Written to BVH text and read back, as a user's file would be.
fn disguise(skeleton: &Skeleton, motion: &Motion) -> BvhClip {
    let n = skeleton.len();
    let c: Vec<DQuat> = (0..n).map(rest_turn).collect();
    let parent_c = |j: usize| skeleton.parents()[j].map_or(DQuat::IDENTITY, |p| c[p]);
    let names = skeleton.names().iter().map(|s| mixamo(s)).collect();
    let offsets = (0..n)
        .map(|j| parent_c(j).inverse() * skeleton.offsets()[j] / INCH)
        .collect();
    let chans = (0..n)
        .map(|j| channels(j, skeleton.channels()[j].iter().any(|ch| !ch.is_rotation())))
        .collect();
    let ends = (0..n)
        .map(|j| skeleton.end_sites()[j].map(|e| c[j].inverse() * e / INCH))
        .collect();
    let disguised =
        Skeleton::new(names, skeleton.parents().to_vec(), offsets, chans, ends).expect("valid");
    let mut rot = Vec::with_capacity(motion.rotations().len());
    let mut pos = Vec::with_capacity(motion.rotations().len());
    for f in 0..motion.frames() {
        for j in 0..n {
            rot.push(parent_c(j).inverse() * motion.rotation(f, j) * c[j]);
            pos.push(parent_c(j).inverse() * motion.translation(f, j) / INCH);
        }
    }
    let m = Motion::new(n, motion.frame_time(), rot, pos).expect("valid");
    let text = write_bvh_string(&disguised, &m, None).expect("writes");
    BvhClip::parse(text.as_bytes(), Path::new("disguised.bvh")).expect("reads back")
}

/// The motion at twice the frame rate: the original frames at even indices, slerp/lerp
/// midpoints between them.
fn double_rate(motion: &Motion) -> Motion {
    let (n, frames) = (motion.joints(), motion.frames());
    let mut rot = Vec::with_capacity((2 * frames - 1) * n);
    let mut pos = Vec::with_capacity((2 * frames - 1) * n);
    for f in 0..frames {
        rot.extend_from_slice(motion.frame_rotations(f));
        pos.extend_from_slice(motion.frame_translations(f));
        if f + 1 < frames {
            for j in 0..n {
                rot.push(motion.rotation(f, j).slerp(motion.rotation(f + 1, j), 0.5));
                pos.push(
                    motion
                        .translation(f, j)
                        .lerp(motion.translation(f + 1, j), 0.5),
                );
            }
        }
    }
    Motion::new(n, motion.frame_time() / 2.0, rot, pos).expect("valid")
}

fn fill(model: &Inbetweener, skeleton: &Skeleton, motion: &Motion, known: &KnownFrames) -> Motion {
    fill_with(model, skeleton, motion, known, &FillOptions::default())
}

fn fill_with(
    model: &Inbetweener,
    skeleton: &Skeleton,
    motion: &Motion,
    known: &KnownFrames,
    opts: &FillOptions,
) -> Motion {
    // Through the retarget even on the model's own skeleton: that is what these tests compare.
    let ch = Target::from(Character::detect(skeleton, motion, known).expect("a humanoid"));
    model.fill(&ch, motion, known, opts).expect("fills")
}

/// Largest distance (cm) between the original's and the disguise's world joint positions over
/// the generated frames, the disguise's frame `rate · f` compared with the original's `f`.
fn worst_difference(
    original: (&Skeleton, &Motion),
    disguised: (&Skeleton, &Motion),
    frames: impl Iterator<Item = usize>,
    rate: usize,
) -> f64 {
    let a = forward_kinematics(original.0, original.1).expect("fk");
    let b = forward_kinematics(disguised.0, disguised.1).expect("fk");
    let mut worst: f64 = 0.0;
    for f in frames {
        for (p, q) in a.frame_positions(f).iter().zip(b.frame_positions(rate * f)) {
            worst = worst.max(p.distance(*q * INCH));
        }
    }
    worst
}

/// A centred 15-frame gap of a `frames`-frame clip, and its mask.
fn centred_gap(frames: usize) -> (std::ops::Range<usize>, KnownFrames) {
    let gap = frames / 2 - 7..frames / 2 + 8;
    let known = KnownFrames::from_gaps(frames, std::slice::from_ref(&gap)).expect("mask");
    (gap, known)
}

fn sample() -> BvhClip {
    BvhClip::parse(SAMPLE.as_bytes(), Path::new("sample.bvh")).expect("the sample loads")
}

/// Rest frames, names, Euler orders and units changed; 30 fps. The fills agree to rounding:
/// the BVH text of the disguise holds 6 decimals of degrees, and the calibration's averages are
/// exactly covariant, so the worst difference is far below a millimetre (measured: ~1e-5 cm).
#[test]
fn a_disguised_rig_fills_to_the_same_world_motion() {
    let model = Inbetweener::default_model().expect("default model");
    let clip = sample();
    let (gap, known) = centred_gap(clip.motion.frames());
    let original = fill(&model, &clip.skeleton, &clip.motion, &known);

    let d = disguise(&clip.skeleton, &clip.motion);
    assert_ne!(d.skeleton.names(), clip.skeleton.names());
    let filled = fill(&model, &d.skeleton, &d.motion, &known);
    let worst = worst_difference(
        (&clip.skeleton, &original),
        (&d.skeleton, &filled),
        gap.clone(),
        1,
    );
    eprintln!("disguised rig: worst world-position difference {worst:.3e} cm");
    assert!(worst < 1e-3, "worst difference {worst} cm");
    // The fill did something: the generated frames differ from interpolation.
    let interp = mib_core::baseline::interpolate(&clip.motion, &known).expect("interp");
    let moved = worst_difference(
        (&clip.skeleton, &original),
        (&clip.skeleton, &interp),
        gap,
        1,
    );
    assert!(
        moved > 0.5 * INCH,
        "the model's fill equals interpolation ({moved} cm)"
    );
}

/// The same, at 60 fps: the model sees the clip resampled to its 30 fps, anchored on the last
/// known frame before the gap, so its input frames are the original's frames. What differs is
/// the calibration, measured on twice as many frames (the midpoints are interpolated poses,
/// whose anatomical frames are not the originals'): its rotations move by hundredths of a
/// degree, which moves the joints by well under a millimetre (measured: 0.03 cm). Bound: 0.1 cm,
/// 0.06 % of the body's height and fifty times below the fill's own error mid-gap (≈ 5 cm).
#[test]
fn a_disguised_rig_at_60_fps_fills_to_the_same_world_motion() {
    let model = Inbetweener::default_model().expect("default model");
    let clip = sample();
    let (gap, known) = centred_gap(clip.motion.frames());
    // The retarget alone: the clean-up works at the clip's own rate (its blends, its velocity
    // estimates), so at another rate it is not the same function of the world motion.
    let raw = FillOptions {
        cleanup: None,
        ..FillOptions::default()
    };
    let original = fill_with(&model, &clip.skeleton, &clip.motion, &known, &raw);

    let d = disguise(&clip.skeleton, &clip.motion);
    let fast = double_rate(&d.motion);
    // The gap: every 60 fps frame strictly between the known frames around the 30 fps gap.
    let fast_gap = 2 * gap.start - 1..2 * (gap.end - 1) + 2;
    let fast_known = KnownFrames::from_gaps(fast.frames(), &[fast_gap]).expect("mask");
    let filled = fill_with(&model, &d.skeleton, &fast, &fast_known, &raw);
    let worst = worst_difference((&clip.skeleton, &original), (&d.skeleton, &filled), gap, 2);
    eprintln!("disguised rig at 60 fps: worst world-position difference {worst:.3e} cm");
    assert!(worst < 0.1, "worst difference {worst} cm");
}

/// The same clip with Z up: the root turned +90° about X (+Y becomes +Z), in the root's rotation,
/// translation and offset.
fn z_up(skeleton: &Skeleton, motion: &Motion) -> (Skeleton, Motion) {
    let w = DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2);
    let n = skeleton.len();
    let roots: Vec<bool> = skeleton.parents().iter().map(Option::is_none).collect();
    let offsets = (0..n)
        .map(|j| {
            if roots[j] {
                w * skeleton.offsets()[j]
            } else {
                skeleton.offsets()[j]
            }
        })
        .collect();
    let turned = Skeleton::new(
        skeleton.names().to_vec(),
        skeleton.parents().to_vec(),
        offsets,
        skeleton.channels().to_vec(),
        skeleton.end_sites().to_vec(),
    )
    .expect("valid");
    let mut rot = motion.rotations().to_vec();
    let mut pos = motion.translations().to_vec();
    for f in 0..motion.frames() {
        for j in (0..n).filter(|&j| roots[j]) {
            rot[f * n + j] = w * rot[f * n + j];
            pos[f * n + j] = w * pos[f * n + j];
        }
    }
    let m = Motion::new(n, motion.frame_time(), rot, pos).expect("valid");
    (turned, m)
}

/// A Z-up description of the clip fills, clean-up included, to the same world motion turned
/// back: the up axis is detected, and the floor, contacts and lift follow it.
#[test]
fn a_z_up_clip_fills_to_the_same_world_motion() {
    let model = Inbetweener::default_model().expect("default model");
    let clip = sample();
    let (gap, known) = centred_gap(clip.motion.frames());
    let original = fill(&model, &clip.skeleton, &clip.motion, &known);
    let (sk, m) = z_up(&clip.skeleton, &clip.motion);
    let filled = fill(&model, &sk, &m, &known);
    let a = forward_kinematics(&clip.skeleton, &original).expect("fk");
    let b = forward_kinematics(&sk, &filled).expect("fk");
    let back = DQuat::from_rotation_x(-std::f64::consts::FRAC_PI_2);
    let mut worst: f64 = 0.0;
    for f in gap {
        for (p, q) in a.frame_positions(f).iter().zip(b.frame_positions(f)) {
            worst = worst.max(p.distance(back * *q));
        }
    }
    eprintln!("Z-up clip: worst world-position difference {worst:.3e} cm");
    assert!(worst < 1e-3, "worst difference {worst} cm");
}

/// Largest distance (cm) between world joint positions of two motions of one skeleton, frame by
/// frame.
fn worst_same_skeleton(skeleton: &Skeleton, a: &Motion, b: &Motion) -> f64 {
    let pa = forward_kinematics(skeleton, a).expect("fk");
    let pb = forward_kinematics(skeleton, b).expect("fk");
    let mut worst: f64 = 0.0;
    for f in 0..a.frames() {
        for (p, q) in pa.frame_positions(f).iter().zip(pb.frame_positions(f)) {
            worst = worst.max(p.distance(*q));
        }
    }
    worst
}

/// Training data from any rig (`mib export --retarget`): the whole clip retargeted onto the
/// model's skeleton at the model's rate. The disguised clip at 60 fps gives the model-skeleton
/// motion of the original at 30 fps (its even frames are the originals; the odd ones are
/// dropped by the resampling), to the same tolerance as the fills above; and the original,
/// retargeted onto its own skeleton, comes back close to itself.
#[test]
fn a_disguised_rig_at_60_fps_retargets_to_the_same_training_motion() {
    let model = Inbetweener::default_model().expect("default model");
    let clip = sample();
    let all = KnownFrames::all(clip.motion.frames());
    let own = Character::detect(&clip.skeleton, &clip.motion, &all).expect("a humanoid");
    let original = model
        .retarget_motion(&own, &clip.motion)
        .expect("retargets");
    assert_eq!(original.frames(), clip.motion.frames());
    assert_eq!(original.joints(), model.skeleton().len());
    let to_itself = worst_same_skeleton(&clip.skeleton, &clip.motion, &original);
    eprintln!("the model's own skeleton onto itself: worst difference {to_itself:.3e} cm");
    assert!(to_itself < 1.0, "worst difference {to_itself} cm");

    let d = disguise(&clip.skeleton, &clip.motion);
    let fast = double_rate(&d.motion);
    let fast_all = KnownFrames::all(fast.frames());
    let ch = Character::detect(&d.skeleton, &fast, &fast_all).expect("a humanoid");
    let got = model.retarget_motion(&ch, &fast).expect("retargets");
    assert_eq!(got.frames(), clip.motion.frames());
    assert!((got.frame_time() - clip.motion.frame_time()).abs() < 1e-9);
    let worst = worst_same_skeleton(model.skeleton(), &original, &got);
    eprintln!("disguised rig at 60 fps, retargeted: worst difference {worst:.3e} cm");
    assert!(worst < 0.1, "worst difference {worst} cm");
}

/// The same clip in metres: every offset, end site and translation divided by 100.
fn in_metres(skeleton: &Skeleton, motion: &Motion) -> (Skeleton, Motion) {
    let scaled = Skeleton::new(
        skeleton.names().to_vec(),
        skeleton.parents().to_vec(),
        skeleton.offsets().iter().map(|o| *o / 100.0).collect(),
        skeleton.channels().to_vec(),
        skeleton
            .end_sites()
            .iter()
            .map(|e| e.map(|e| e / 100.0))
            .collect(),
    )
    .expect("valid");
    let pos = motion.translations().iter().map(|t| *t / 100.0).collect();
    let m = Motion::new(
        skeleton.len(),
        motion.frame_time(),
        motion.rotations().to_vec(),
        pos,
    )
    .expect("valid");
    (scaled, m)
}

/// A clip in metres fills, clean-up included, to the same world motion scaled by 100: the
/// clean-up's heights, contact thresholds and floor clearance are in body-height units, not in
/// the file's.
#[test]
fn a_clip_in_metres_fills_to_the_same_world_motion() {
    let model = Inbetweener::default_model().expect("default model");
    let clip = sample();
    let (gap, known) = centred_gap(clip.motion.frames());
    let original = fill(&model, &clip.skeleton, &clip.motion, &known);
    let (sk, m) = in_metres(&clip.skeleton, &clip.motion);
    let filled = fill(&model, &sk, &m, &known);
    let a = forward_kinematics(&clip.skeleton, &original).expect("fk");
    let b = forward_kinematics(&sk, &filled).expect("fk");
    let mut worst: f64 = 0.0;
    for f in gap {
        for (p, q) in a.frame_positions(f).iter().zip(b.frame_positions(f)) {
            worst = worst.max(p.distance(*q * 100.0));
        }
    }
    eprintln!("clip in metres: worst world-position difference {worst:.3e} cm");
    assert!(worst < 1e-3, "worst difference {worst} cm");
}

/// `Inbetweener::target` chooses the way a clip is filled, so that no front end does: the
/// model's own skeleton at its rate directly, the same skeleton at another rate and any other
/// rig through a character, and a skeleton with no humanoid not at all. A fill on the chosen
/// target is the fill of that path.
#[test]
fn the_target_is_chosen_from_the_clip() {
    let model = Inbetweener::default_model().expect("default model");
    let clip = sample();
    let (_, known) = centred_gap(clip.motion.frames());
    let own = model
        .target(&clip.skeleton, &clip.motion, &known)
        .expect("own rig");
    assert!(own.is_model());
    let opts = FillOptions::default();
    model
        .check(&own, &clip.motion, &known, &opts)
        .expect("accepted");
    assert_eq!(
        model
            .fill(&own, &clip.motion, &known, &opts)
            .expect("fills"),
        model
            .fill(&Target::Model, &clip.motion, &known, &opts)
            .expect("fills"),
    );

    let fast = double_rate(&clip.motion);
    let (_, fast_known) = centred_gap(fast.frames());
    let at_60 = model
        .target(&clip.skeleton, &fast, &fast_known)
        .expect("own rig at 60 fps");
    assert!(at_60.character().is_some(), "another rate is retargeted");

    let d = disguise(&clip.skeleton, &clip.motion);
    let other = model
        .target(&d.skeleton, &d.motion, &known)
        .expect("a disguised rig");
    let ch = other.character().expect("another rig is retargeted");
    assert_eq!(ch.skeleton().names(), d.skeleton.names());
    // The clean-up and the physics measure in the target's units: inches here.
    let (own_units, other_units) = (
        model.ground(&own).units_per_cm,
        model.ground(&other).units_per_cm,
    );
    assert!(
        (other_units * INCH / own_units - 1.0).abs() < 1e-3,
        "{own_units} against {other_units} per cm"
    );

    // Two joints are no humanoid: refused with the reason, before any fill.
    let chain = Skeleton::new(
        vec!["a".into(), "b".into()],
        vec![None, Some(0)],
        vec![DVec3::ZERO, DVec3::Y],
        vec![
            vec![
                Channel::Xposition,
                Channel::Yposition,
                Channel::Zposition,
                Channel::Zrotation,
                Channel::Xrotation,
                Channel::Yrotation,
            ],
            vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation],
        ],
        vec![None, Some(DVec3::Y)],
    )
    .expect("a chain");
    let still = Motion::new(
        2,
        1.0 / 30.0,
        vec![DQuat::IDENTITY; 40],
        vec![DVec3::ZERO; 40],
    )
    .expect("20 frames");
    let mask = KnownFrames::from_gaps(20, &[5..10]).expect("mask");
    assert!(model.target(&chain, &still, &mask).is_err());
}
