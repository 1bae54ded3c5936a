//! The viewer draws and frames the body, not bookkeeping joints, on real clips: the committed
//! Bandai-Namco sample after a real model fill (its `joint_Root` then carries the model's
//! values), Bandai clips of the dataset, and the foreign skeletons under `../shared/data`
//! (whose root is the hips, so nothing may be left out).
//!
//! The dataset and the foreign clips are optional: without them these tests print why they
//! skip; with `MIB_REQUIRE_DATA=1` (CI) a missing directory fails instead.

use glam::{DVec3, Vec3};
use mib_core::{KnownFrames, MaskSidecar, save_bvh};
use mib_model::{Inbetweener, SamplerKind};
use mib_view::Track;
use mib_view::fill::{FillJob, FillMethod, FillRequest, ModelFill, fill_masks};
use mib_view::scene::{SceneOptions, build_scene, scene_bounds};
use mib_view::track::BoneEnd;
use std::path::{Path, PathBuf};
use std::sync::Arc;

const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../mib-cli/assets/sample.bvh");

/// `dir` if it exists, else `None` with a printed reason (a failure under `MIB_REQUIRE_DATA=1`).
fn optional_dir(dir: PathBuf, how: &str) -> Option<PathBuf> {
    if dir.is_dir() {
        return Some(dir);
    }
    let reason = format!("{} not found ({how})", dir.display());
    if std::env::var("MIB_REQUIRE_DATA").is_ok_and(|v| v == "1") {
        panic!("MIB_REQUIRE_DATA=1 but {reason}");
    }
    eprintln!("skipping: {reason}");
    None
}

/// Asserts that `track` leaves out exactly `want` (by name), draws no bone and no sphere at a
/// left-out joint, and frames only the body.
fn assert_body_only(track: &Track, want: &[&str]) {
    let names = track.skeleton.names();
    let got: Vec<&str> = track
        .bookkeeping
        .iter()
        .map(|&j| names[j].as_str())
        .collect();
    assert_eq!(got, want, "{}: bookkeeping joints", track.name);
    for b in &track.bones {
        assert!(
            !track.bookkeeping.contains(&b.from)
                && !matches!(b.to, BoneEnd::Joint(j) if track.bookkeeping.contains(&j)),
            "{}: bone {b:?} touches a bookkeeping joint",
            track.name
        );
    }
    let opts = SceneOptions::default();
    let bounds = scene_bounds(&[track], None, &opts);
    let mut body = mib_view::track::Bounds::EMPTY;
    for f in 0..track.frames() {
        for &j in &track.drawn_joints {
            body.add(track.poses.frame_positions(f)[j].as_vec3());
        }
    }
    // The framing box is the body's (grown by its End Sites at most by a bone's length).
    let slack = Vec3::splat(track.size * 0.3);
    assert!(
        bounds.min.cmpge(body.min - slack).all() && bounds.max.cmple(body.max + slack).all(),
        "{}: framing {bounds:?} reaches beyond the body {body:?}",
        track.name
    );
    // Every drawn bone of a frame starts at a body joint.
    let scene = build_scene(&[track], None, track.frames() / 2, &opts);
    assert_eq!(scene.solid.bones.len(), track.bones.len());
    // Floor markers: a cross (two flat bars) per bookkeeping joint, a square per foot joint in
    // contact.
    let f = track.frames() / 2;
    let held = track.contacts.as_ref().map_or(0, |c| {
        c.joints.iter().filter(|&&j| c.is_contact(f, j)).count()
    });
    assert_eq!(
        scene.solid.markers.len(),
        2 * track.bookkeeping.len() + held
    );
}

/// Largest side of the box around joint `j`'s world positions over the clip.
fn travel(track: &Track, j: usize) -> f64 {
    let (mut lo, mut hi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    for f in 0..track.frames() {
        let p = track.poses.frame_positions(f)[j];
        lo = lo.min(p);
        hi = hi.max(p);
    }
    (hi - lo).max_element()
}

#[test]
fn the_bandai_sample_filled_by_the_model_draws_only_the_body() {
    let clip = mib_core::BvhClip::load(Path::new(SAMPLE)).expect("the sample clip loads");
    let frames = clip.motion.frames();
    let (input, result) = fill_masks(&KnownFrames::all(frames), 50..65).expect("valid range");
    let request = FillRequest {
        method: FillMethod::Model,
        model: Some(ModelFill {
            model: Arc::new(Inbetweener::default_model().expect("the embedded model loads")),
            name: "default".into(),
            sampler: SamplerKind::Ddim { steps: 5 },
            seed: 3,
        }),
    };
    let job = FillJob::spawn(
        request,
        clip.skeleton.clone(),
        clip.motion.clone(),
        input,
        "sample.bvh".into(),
        || {},
    )
    .expect("thread");
    let filled = job.wait().expect("the model fills the gap");

    // Through a file, as `mib-view filled.bvh` sees it.
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("filled.bvh");
    save_bvh(&path, &clip.skeleton, &filled, Some(&clip.source)).expect("saves");
    MaskSidecar::new(&result, "sample.bvh", "model", None)
        .write_beside(&path)
        .expect("mask saves");
    let track = Track::load(&path, None).expect("loads");
    eprintln!(
        "joint_Root travels {:.2e}, Hips {:.1} (cm); hips start {:.0} cm from the root",
        travel(&track, 0),
        travel(&track, 1),
        track.poses.frame_positions(0)[1].distance(track.poses.frame_positions(0)[0])
    );
    let r0 = track.poses.frame_rotations(0)[0];
    eprintln!(
        "joint_Root turns by up to {:.2e} rad",
        (0..track.frames())
            .map(|f| track.poses.frame_rotations(f)[0].angle_between(r0))
            .fold(0.0, f64::max)
    );
    assert_body_only(&track, &["joint_Root"]);
    assert_eq!(track.trajectory_joint, 1, "Hips");

    let original = Track::load(Path::new(SAMPLE), None).expect("loads");
    assert_body_only(&original, &["joint_Root"]);
}

#[test]
fn bandai_dataset_clips_leave_out_joint_root() {
    let dir = std::env::var_os("MIB_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/bandai2"));
    let Some(val) = optional_dir(
        dir.join("val"),
        "the Bandai-Namco dataset; `cargo xtask data` unpacks it, or set MIB_DATA_DIR",
    ) else {
        return;
    };
    let mut clips: Vec<PathBuf> = std::fs::read_dir(&val)
        .expect("the dataset directory reads")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "bvh"))
        .collect();
    clips.sort();
    assert!(!clips.is_empty(), "no BVH in {}", val.display());
    // Every tenth clip: all styles and actions, in a few seconds.
    for path in clips.iter().step_by(10) {
        let track = Track::load(path, None).expect("a dataset clip loads");
        assert_body_only(&track, &["joint_Root"]);
    }
}

#[test]
fn foreign_skeletons_rooted_at_the_hips_leave_out_nothing() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/foreign");
    let Some(dir) = optional_dir(dir, "the foreign clips beside the repository") else {
        return;
    };
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).expect("the directory reads") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "bvh") {
            let track = Track::load(&path, None).expect("a foreign clip loads");
            assert_body_only(&track, &[]);
            n += 1;
        }
    }
    assert!(n > 0, "no BVH in {}", dir.display());
}

/// The sample clip described Z-up (its root's offset, rotation and translation turned +90°
/// about X): the viewer stands it upright, so it draws the same poses, floor and size as the
/// Y-up clip, and marks the same feet in contact (measured along the clip's own up).
#[test]
fn a_z_up_clip_stands_upright_with_the_same_contacts() {
    use glam::DQuat;
    use mib_core::{Motion, Skeleton};
    let clip = mib_core::BvhClip::load(Path::new(SAMPLE)).expect("the sample clip loads");
    let (s, m) = (&clip.skeleton, &clip.motion);
    let w = DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2);
    let n = s.len();
    let root = |j: usize| s.parents()[j].is_none();
    let offsets = (0..n)
        .map(|j| {
            if root(j) {
                w * s.offsets()[j]
            } else {
                s.offsets()[j]
            }
        })
        .collect();
    let turned = Skeleton::new(
        s.names().to_vec(),
        s.parents().to_vec(),
        offsets,
        s.channels().to_vec(),
        s.end_sites().to_vec(),
    )
    .expect("valid");
    let (mut rot, mut pos) = (m.rotations().to_vec(), m.translations().to_vec());
    for f in 0..m.frames() {
        for j in (0..n).filter(|&j| root(j)) {
            rot[f * n + j] = w * rot[f * n + j];
            pos[f * n + j] = w * pos[f * n + j];
        }
    }
    let z_up = Motion::new(n, m.frame_time(), rot, pos).expect("valid");
    let known = KnownFrames::all(m.frames());
    let y = Track::new("y".into(), s.clone(), m.clone(), known.clone()).expect("a track");
    let z = Track::new("z".into(), turned, z_up, known).expect("a track");
    for (a, b) in y.poses.positions().iter().zip(z.poses.positions()) {
        assert!(a.distance(*b) < 1e-6, "{a} drawn as {b}");
    }
    assert!((y.floor - z.floor).abs() < 1e-3 && (y.size - z.size).abs() < 1e-3);
    let (cy, cz) = (y.contacts.expect("contacts"), z.contacts.expect("contacts"));
    assert_eq!(cy.flags, cz.flags);
    assert!(
        cy.flags.iter().any(|&c| c),
        "the sample's feet touch the floor"
    );
}
