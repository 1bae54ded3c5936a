//! A headless Bevy app (no window, no renderer: `MinimalPlugins`, assets, transforms,
//! animation): a transition generated on the `AsyncComputeTaskPool` through `MibPlugin`, played
//! as an `AnimationClip` on spawned joint entities; after every update each joint's
//! `GlobalTransform` is compared with mib-core's forward kinematics of the same motion at the
//! player's time.
//!
//! Tolerance: Bevy animates in `f32`, mib in `f64`. The sample's joints lie within a few metres
//! of the origin (in centimetres), where one `f32` step is about 3e-5 cm; a chain of up to eight
//! joints compounds a few such roundings per joint. Measured worst: 8.6e-5 cm and 8.4e-7 rad.
//! The bounds, 1e-3 cm and 1e-5 rad, are about ten times that, and any wrong joint order,
//! curve, parent or interpolation is off by centimetres and whole degrees.

use std::path::Path;
use std::time::{Duration, Instant};

use bevy::animation::{AnimationClip, AnimationPlayer, AnimationPlugin};
use bevy::asset::{AssetPlugin, Assets};
use bevy::prelude::*;
use bevy::time::TimeUpdateStrategy;
use bevy::transform::TransformPlugin;
use glam::{DQuat, DVec3};
use mib_bevy::{
    FillFailed, FillRequest, Filled, MibModel, MibPlugin, SkeletonJoints, motion_clip, play,
    spawn_fill, spawn_skeleton,
};
use mib_core::{BvhClip, Motion, forward_kinematics};
use mib_model::{FillOptions, SamplerKind, Target, TransitionOptions};

const SAMPLE: &str = include_str!("../../mib-cli/assets/sample.bvh");

const MAX_POSITION_CM: f64 = 1e-3;
const MAX_ANGLE_RAD: f64 = 1e-5;

/// The motion's local pose at `t` seconds as Bevy samples it: slerp and lerp between the two
/// keyframes around `t` (keyframe times rounded to `f32`, as in the clip).
fn pose_at(motion: &Motion, t: f32) -> Motion {
    let times: Vec<f32> = (0..motion.frames())
        .map(|f| (f as f64 * motion.frame_time()) as f32)
        .collect();
    let last = motion.frames() - 1;
    let (lo, u) = if t <= times[0] {
        (0, 0.0)
    } else if t >= times[last] {
        (last - 1, 1.0)
    } else {
        let hi = times.partition_point(|&x| x <= t).min(last);
        let lo = hi - 1;
        let u = (t - times[lo]) as f64 / (times[hi] - times[lo]) as f64;
        (lo, u)
    };
    let j = motion.joints();
    let rot: Vec<DQuat> = (0..j)
        .map(|k| motion.rotation(lo, k).slerp(motion.rotation(lo + 1, k), u))
        .collect();
    let pos: Vec<DVec3> = (0..j)
        .map(|k| {
            motion
                .translation(lo, k)
                .lerp(motion.translation(lo + 1, k), u)
        })
        .collect();
    Motion::new(j, motion.frame_time(), rot, pos).expect("one frame")
}

/// The angle between two rotations, well conditioned near zero (`DQuat::angle_between` takes
/// the arccosine of a dot product close to 1, which alone costs 1e-3 rad for `f32` inputs).
fn angle(a: DQuat, b: DQuat) -> f64 {
    let d = a.inverse() * b;
    2.0 * DVec3::new(d.x, d.y, d.z).length().atan2(d.w.abs())
}

#[test]
fn a_generated_transition_plays_as_mib_core_poses_it() {
    let clip = BvhClip::parse(SAMPLE.as_bytes(), Path::new("sample.bvh")).expect("sample");
    let (a, b) = (
        clip.motion.slice(0..45).expect("A"),
        clip.motion.slice(70..115).expect("B"),
    );
    let mut app = App::new();
    app.add_plugins((
        MinimalPlugins,
        AssetPlugin::default(),
        TransformPlugin,
        AnimationPlugin,
        MibPlugin,
    ));
    let model = MibModel::default_model().expect("default model");
    app.insert_resource(model.clone());

    // The transition, on the task pool: updates go on while it runs.
    let world = app.world_mut();
    let holder = world.spawn_empty().id();
    let request = FillRequest::Transition {
        a: a.clone(),
        b: b.clone(),
        frames: 20,
        options: TransitionOptions {
            fill: FillOptions {
                sampler: SamplerKind::Ddim { steps: 5 },
                ..FillOptions::default()
            },
            ..TransitionOptions::default()
        },
    };
    spawn_fill(
        &mut world.commands(),
        holder,
        &model,
        Target::Model,
        request,
    );
    world.flush();
    let start = Instant::now();
    let mut updates_while_filling = 0;
    let filled = loop {
        app.update();
        let world = app.world();
        if let Some(f) = world.get::<Filled>(holder) {
            break f.clone();
        }
        if let Some(FillFailed(e)) = world.get::<FillFailed>(holder) {
            panic!("the transition failed: {e}");
        }
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the fill task did not finish"
        );
        updates_while_filling += 1;
        std::thread::sleep(Duration::from_millis(2));
    };
    println!("{updates_while_filling} updates ran while the transition was generated");
    let motion = filled.motion;
    assert_eq!(motion.frames(), 45 + 20 + 45);
    assert_eq!(
        filled.known.generated().collect::<Vec<_>>(),
        (45..65).collect::<Vec<_>>()
    );
    for f in 0..45 {
        assert_eq!(motion.frame_rotations(f), a.frame_rotations(f));
    }

    // Play it on spawned joints, a time step that lands between keyframes.
    let dt = motion.frame_time();
    app.insert_resource(TimeUpdateStrategy::ManualDuration(Duration::from_secs_f64(
        1.9 * dt,
    )));
    let world = app.world_mut();
    let handle = world
        .resource_mut::<Assets<AnimationClip>>()
        .add(motion_clip(&clip.skeleton, &motion).expect("clip"));
    let root = spawn_skeleton(&mut world.commands(), &clip.skeleton, &motion, 0).expect("spawns");
    world.flush();
    play(&mut world.commands(), root, handle, true);
    world.flush();

    let (mut worst_cm, mut worst_rad, mut checked) = (0.0f64, 0.0f64, 0);
    let mut times = Vec::new();
    for update in 0..80 {
        app.update();
        let world = app.world_mut();
        let player = world.get::<AnimationPlayer>(root).expect("player");
        let Some((_, active)) = player.playing_animations().next() else {
            panic!("the clip is not playing");
        };
        let t = active.seek_time();
        // The graph is threaded on the first update after it is added.
        if update < 2 {
            continue;
        }
        times.push(t);
        let expected = forward_kinematics(&clip.skeleton, &pose_at(&motion, t)).expect("fk");
        let joints = world
            .get::<SkeletonJoints>(root)
            .expect("joints")
            .joints
            .clone();
        for (j, e) in joints.iter().enumerate() {
            let g = world.get::<GlobalTransform>(*e).expect("global transform");
            let (_, r, p) = g.to_scale_rotation_translation();
            let p = DVec3::new(p.x as f64, p.y as f64, p.z as f64);
            let r = DQuat::from_xyzw(r.x as f64, r.y as f64, r.z as f64, r.w as f64);
            worst_cm = worst_cm.max((p - expected.frame_positions(0)[j]).length());
            worst_rad = worst_rad.max(angle(r, expected.frame_rotations(0)[j]));
            checked += 1;
        }
    }
    println!(
        "{checked} joint poses over {} updates: worst {worst_cm:.2e} cm, {worst_rad:.2e} rad",
        times.len()
    );
    // The updates covered the generated frames and wrapped around the loop.
    assert!(
        times
            .iter()
            .any(|&t| (45.0 * dt..65.0 * dt).contains(&(t as f64)))
    );
    assert!(times.windows(2).any(|w| w[1] < w[0]), "the loop wrapped");
    assert!(worst_cm < MAX_POSITION_CM, "{worst_cm} cm");
    assert!(worst_rad < MAX_ANGLE_RAD, "{worst_rad} rad");
}
